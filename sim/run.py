"""`python -m sim.run`: fly one mission and write its results.

Example: python -m sim.run --strategy adaptive --out runs/adaptive --video runs/adaptive/mission.mp4

Every input is checked before anything expensive loads: the options by argparse and
MissionConfig, the output folder and the video path, the field specs, the weights; what needs a
field (the eval region, the size of the plan) as soon as that field is loaded, before the network,
the world and the flight. A bad input prints one message naming the option or file.

Exit status: 0 completed, 1 an unexpected failure (e.g. the disk filled while writing), 2 bad
input, 3 the flight diverged (what was flown is saved), 130 interrupted by SIGINT (Ctrl-C), 143
by SIGTERM. An interrupt prints one line saying where the run stopped and what was kept, and
leaves no partial output: the output folder is replaced as a whole only when the new set is
complete (sim.mission.results).
"""
from __future__ import annotations

import argparse
import signal
import sys
from contextlib import nullcontext
from pathlib import Path

from planner.altitudes import DEFAULT_GSD_LEVELS_CM
from planner.strategies import STRATEGY_NAMES
from sim.cli import gsd_levels, parse_compute_time, parse_gsd, parse_region, parse_seed, wind
from sim.flight.profiles import DEFAULT_PROFILE, PROFILES
from sim.interrupts import Interrupted, RunState, interrupts_raise
from sim.mission.config import DEFAULT_INIT_FIELD_SPEC, SENSOR_NOISE, MissionConfig
from sim.world.field_io import MAX_SEED, check_field_spec

EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3
EXIT_SIGNAL_BASE = 128
"""An interrupted run exits 128 + the signal's number, like a shell: 130 for SIGINT, 143 for SIGTERM."""


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m sim.run", description="Fly an adaptive UAV mapping mission in PyBullet.")
    ap.add_argument("--strategy", required=True, choices=STRATEGY_NAMES, help="path planning strategy")
    ap.add_argument("--gsd", type=parse_gsd, default=None, help="lawnmower GSD in cm/px (default: the highest level)")
    ap.add_argument("--field", default=None,
                    help="mission field: a field folder, a WeedMap folder, or synthetic:SEED[:WxH] (default synthetic:SEED)")
    ap.add_argument("--init-field", default=DEFAULT_INIT_FIELD_SPEC,
                    help=f"labelled field for the offline initialisation (default {DEFAULT_INIT_FIELD_SPEC})")
    ap.add_argument("--gsd-levels", type=gsd_levels, default=DEFAULT_GSD_LEVELS_CM,
                    help="GSD levels in cm/px, comma separated (default 1.0,1.5,2.0,2.5,3.0)")
    ap.add_argument("--renderer", choices=("auto", "egl", "tiny"), default="auto")
    ap.add_argument("--seed", type=parse_seed, default=0,
                    help=f"seed of the default field and of the GP optimiser, 0 .. {MAX_SEED}")
    ap.add_argument("--compute-time", type=parse_compute_time, default=None, metavar="measured|SECONDS",
                    help="hover time per segmentation / decision: the measured compute (default) or fixed seconds")
    ap.add_argument("--weights", type=Path, default=None, help="ERFNet weights (default: the shipped assets/erfnet_weights.pt)")
    ap.add_argument("--price-scale", type=float, default=1.0,
                    help="scale of the price of time (default 1: the slope of the init field's lawnmower curve); "
                         "lower values descend more")
    ap.add_argument("--eval-region", type=parse_region, default=None, metavar="X0,Y0,X1,Y1",
                    help="also report the map's mIoU inside this rectangle (metres), e.g. a part held out from training")
    ap.add_argument("--vehicle", default=DEFAULT_PROFILE,
                    help=f"vehicle profile: {', '.join(PROFILES)} or a profile .json file (default {DEFAULT_PROFILE})")
    ap.add_argument("--wind", type=wind, default=(0.0, 270.0), metavar="SPEED[:FROM_DEG]",
                    help="mean wind at 6.1 m in m/s with Dryden gusts, and where it comes from (default 0: calm)")
    ap.add_argument("--sensor-noise", choices=SENSOR_NOISE, default="none",
                    help="noise on the state the controller sees (rtk: RTK-GNSS-like; default none)")
    ap.add_argument("--out", type=Path, default=None,
                    help="output folder for results.json, figures and telemetry (replaced as a whole by a complete set)")
    ap.add_argument("--video", type=Path, default=None, help="write an H.264 mp4 of the mission")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


# ------------------------------------------------------------------------------ checks and run


def check_inputs(args: argparse.Namespace) -> MissionConfig:
    """Everything that can be checked without loading a field: the options, the output folder,
    the video path, the field specs and the weights. ValueError / FileNotFoundError name the option."""
    from sim.mission.results import check_output_folder

    if args.out is not None:
        check_output_folder(args.out, "--out")
    if args.video is not None:
        check_video_path(args.video, args.out)
    config = MissionConfig(
        strategy=args.strategy, field=args.field, init_field=args.init_field, gsd_levels_cm=args.gsd_levels,
        lawnmower_gsd_cm=args.gsd, renderer=args.renderer, seed=args.seed, compute_time_s=args.compute_time,
        weights=args.weights, eval_region_m=args.eval_region, price_scale=args.price_scale, vehicle=args.vehicle,
        wind_mps=args.wind[0], wind_from_deg=args.wind[1], sensor_noise=args.sensor_noise,
    )
    specs = [("--field", config.field_spec)] + ([("--init-field", config.init_field)] if config.adaptive else [])
    for option, spec in specs:
        _named(option, check_field_spec, spec)
    if args.weights is not None:
        from perception.weights import load_weights

        _named("--weights", load_weights, args.weights)  # readable, ERFNet's keys and shapes, finite
    return config


def _named(option: str, check, *values) -> None:
    """Run a check whose message names the file or spec; prefix the option it came from."""
    try:
        check(*values)
    except FileNotFoundError as exc:
        raise FileNotFoundError(f"{option}: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"{option}: {exc}") from None


def check_video_path(video: Path, out: Path | None) -> None:
    """--video: an .mp4 file name, not a folder, that can be created (inside --out it is part of the set)."""
    from sim.mission.results import check_creatable

    if video.suffix.lower() != ".mp4":
        raise ValueError(f"--video: expected a .mp4 file name, got {video}")
    if video.is_dir():
        raise ValueError(f"--video {video}: is a folder (expected a .mp4 file name)")
    if out is not None and video.resolve() == out.resolve():
        raise ValueError(f"--video {video}: is the --out folder itself (expected a .mp4 file inside or beside it)")
    if _inside(video, out):
        return  # written into the output set's staging folder, checked with --out
    check_creatable(video.resolve().parent, f"--video {video}")


def _inside(path: Path, folder: Path | None) -> bool:
    return folder is not None and path.resolve().is_relative_to(folder.resolve())


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    state = RunState(out=args.out)
    with interrupts_raise():
        try:
            return _run(args, state)
        except (Interrupted, KeyboardInterrupt) as exc:
            signum = exc.signum if isinstance(exc, Interrupted) else signal.SIGINT
            print(state.interrupted(signum), file=sys.stderr)
            return EXIT_SIGNAL_BASE + signum


def _run(args: argparse.Namespace, state: RunState) -> int:
    """Check, build and fly; bad input is exit 2 with one message, nothing written."""
    try:
        config = check_inputs(args)
        state.previous_set = args.out is not None and (args.out / "results.json").is_file()
        # imports that load torch and PyBullet wait until the command line is known to be sane
        from sim.mission.conductor import Mission

        state.mission = Mission(config, progress=None, log=lambda m: print(m, file=sys.stderr))
        return _fly(state.mission, args, state)
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_FAILED


def _fly(mission, args, state: RunState) -> int:
    """The mission inside the output set: its staging folder (beside --out) receives the outputs
    and the video when that lies inside --out; it replaces --out only when complete."""
    from tqdm import tqdm

    from sim.mission.results import output_set, results_dict

    bar = None if args.no_progress else tqdm(total=0, unit="wp", desc="mission", file=sys.stderr)

    def progress(done: int, total: int) -> None:
        state.images, state.planned = done, total
        if bar is not None:
            bar.total = total
            bar.update(done - bar.n)

    mission.progress = progress
    try:
        with output_set(args.out) if args.out is not None else nullcontext(None) as staging:
            result = _fly_and_write(mission, args, state, staging)
        state.written, state.stage = args.out is not None, "after the outputs were written"
    except RuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        if bar is not None:
            bar.close()
    summary = results_dict(result)
    if args.out is not None:
        print(f"wrote {args.out / 'results.json'}", file=sys.stderr)
    t = summary["time_s"]
    print(f"{summary['strategy']} on {summary['field']}: mIoU {summary['miou']:.3f} "
          f"(crop/weed {summary['miou_interest']:.3f}), mission {t['total']:.1f} s "
          f"(flight {t['flight']:.1f}, segmentation {t['segmentation']:.1f}, planning {t['planning']:.1f}), "
          f"{summary['images']} images, wall {summary['wall_s']:.1f} s; status {summary['status']}")
    return 0 if result.status == "completed" else EXIT_DIVERGED


def _fly_and_write(mission, args, state: RunState, staging: Path | None):
    """Fly (recording the video if asked), write the outputs into `staging`, then finish the video:
    it is complete only with the outputs. On any failure or interrupt the video is aborted (its
    temporary file removed) and the exception goes on (output_set then removes the staging folder)."""
    from sim.mission.mission_video import MissionVideo
    from sim.mission.results import write_output_files

    video = None
    if args.video is not None:
        inside = staging is not None and _inside(args.video, args.out)
        video = MissionVideo(staging / args.video.resolve().relative_to(args.out.resolve()) if inside else args.video)
        state.staged = True
    try:
        result = mission.run(observer=video)
        state.stage = "while writing the outputs"
        if staging is not None:
            state.staged = True
            write_output_files(result, staging)
        if video is not None:
            video.finish()
    except BaseException:
        if video is not None:
            _abort(video)
        raise
    return result


def _abort(video) -> None:
    """Drop a partial video; its temporary file goes whatever the encoder says on closing."""
    try:
        video.abort()
    except Exception:  # noqa: BLE001 - the abort's own finally has removed the file
        pass


if __name__ == "__main__":
    sys.exit(main())
