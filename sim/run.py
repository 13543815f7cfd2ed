"""`python -m sim.run`: fly one mission and write its results.

Example: python -m sim.run --strategy adaptive --out runs/adaptive --video runs/adaptive/mission.mp4
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from planner.altitudes import DEFAULT_GSD_LEVELS_CM, parse_gsd_levels
from planner.strategies import STRATEGY_NAMES
from sim.mission.config import DEFAULT_INIT_FIELD_SPEC, MissionConfig

EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3


def parse_compute_time(text: str) -> float | None:
    """'measured' -> None (hover for the measured compute time), else fixed seconds >= 0."""
    if text == "measured":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'measured' or a number of seconds, got {text!r}") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"expected seconds >= 0, got {text!r}")
    return value


def _levels(text: str) -> tuple[float, ...]:
    try:
        return parse_gsd_levels(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def parse_region(text: str) -> tuple[float, float, float, float]:
    """'X0,Y0,X1,Y1' in metres (world frame: x east, y north, field from (0, 0))."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X0,Y0,X1,Y1 in metres, got {text!r}") from None
    if len(values) != 4:
        raise argparse.ArgumentTypeError(f"expected four numbers X0,Y0,X1,Y1, got {text!r}")
    return values  # type: ignore[return-value]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m sim.run", description="Fly an adaptive UAV mapping mission in PyBullet.")
    ap.add_argument("--strategy", required=True, choices=STRATEGY_NAMES, help="path planning strategy")
    ap.add_argument("--gsd", type=float, default=None, help="lawnmower GSD in cm/px (default: the highest level)")
    ap.add_argument("--field", default=None,
                    help="mission field: a field folder, a WeedMap folder, or synthetic:SEED[:WxH] (default synthetic:SEED)")
    ap.add_argument("--init-field", default=DEFAULT_INIT_FIELD_SPEC,
                    help=f"labelled field for the offline initialisation (default {DEFAULT_INIT_FIELD_SPEC})")
    ap.add_argument("--gsd-levels", type=_levels, default=DEFAULT_GSD_LEVELS_CM,
                    help="GSD levels in cm/px, comma separated (default 1.0,1.5,2.0,2.5,3.0)")
    ap.add_argument("--renderer", choices=("auto", "egl", "tiny"), default="auto")
    ap.add_argument("--seed", type=int, default=0, help="seed of the default field and of the GP optimiser")
    ap.add_argument("--compute-time", type=parse_compute_time, default=None, metavar="measured|SECONDS",
                    help="hover time per segmentation / decision: the measured compute (default) or fixed seconds")
    ap.add_argument("--weights", type=Path, default=None, help="ERFNet weights (default: the shipped assets/erfnet_weights.pt)")
    ap.add_argument("--price-scale", type=float, default=1.0,
                    help="scale of the price of time (default 1: the slope of the init field's lawnmower curve); "
                         "lower values descend more")
    ap.add_argument("--eval-region", type=parse_region, default=None, metavar="X0,Y0,X1,Y1",
                    help="also report the map's mIoU inside this rectangle (metres), e.g. a part held out from training")
    ap.add_argument("--out", type=Path, default=None, help="output folder for results.json, figures and telemetry")
    ap.add_argument("--video", type=Path, default=None, help="write an H.264 mp4 of the mission")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.video is not None and args.video.suffix.lower() != ".mp4":
        print(f"error: --video: expected a .mp4 file name, got {args.video}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        # imports that load torch and PyBullet wait until the command line is known to be sane
        from sim.mission.conductor import Mission

        config = MissionConfig(
            strategy=args.strategy, field=args.field, init_field=args.init_field, gsd_levels_cm=args.gsd_levels,
            lawnmower_gsd_cm=args.gsd, renderer=args.renderer, seed=args.seed, compute_time_s=args.compute_time,
            weights=args.weights, eval_region_m=args.eval_region, price_scale=args.price_scale,
        )
        mission = Mission(config, progress=None, log=lambda m: print(m, file=sys.stderr))
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return _fly(mission, args)


def _fly(mission, args) -> int:
    from tqdm import tqdm

    from sim.mission.mission_video import MissionVideo
    from sim.mission.results import results_dict, write_outputs

    bar = None if args.no_progress else tqdm(total=0, unit="wp", desc="mission", file=sys.stderr)

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.total = total
            bar.update(done - bar.n)

    mission.progress = progress
    video = None
    try:
        video = MissionVideo(args.video) if args.video is not None else None
        result = mission.run(observer=video)
    except (ValueError, FileNotFoundError, RuntimeError) as exc:
        if video is not None:
            video.abort()
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        if bar is not None:
            bar.close()
    if video is not None:
        video.finish()
    summary = results_dict(result)
    if args.out is not None:
        path = write_outputs(result, args.out)
        print(f"wrote {path}", file=sys.stderr)
    t = summary["time_s"]
    print(f"{summary['strategy']} on {summary['field']}: mIoU {summary['miou']:.3f} "
          f"(crop/weed {summary['miou_interest']:.3f}), mission {t['total']:.1f} s "
          f"(flight {t['flight']:.1f}, segmentation {t['segmentation']:.1f}, planning {t['planning']:.1f}), "
          f"{summary['images']} images, wall {summary['wall_s']:.1f} s; status {summary['status']}")
    return 0 if result.status == "completed" else EXIT_DIVERGED


if __name__ == "__main__":
    sys.exit(main())
