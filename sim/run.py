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
import math
import signal
import sys
import threading
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from planner.altitudes import DEFAULT_GSD_LEVELS_CM, parse_gsd_levels
from planner.strategies import STRATEGY_NAMES
from sim.mission.config import DEFAULT_INIT_FIELD_SPEC, MissionConfig
from sim.world.field_io import MAX_SEED, check_field_spec

EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3
EXIT_SIGNAL_BASE = 128
"""An interrupted run exits 128 + the signal's number, like a shell: 130 for SIGINT, 143 for SIGTERM."""
INTERRUPT_SIGNALS = (signal.SIGINT, signal.SIGTERM)


# ------------------------------------------------------------------------------ argument types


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


def parse_seed(text: str) -> int:
    """An integer 0 .. 2**32 - 1: every generator the seed reaches (numpy, scikit-learn) accepts those."""
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer 0 .. {MAX_SEED}, got {text!r}") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"expected an integer 0 .. {MAX_SEED}, got {text!r}")
    return value


def parse_gsd(text: str) -> float:
    """A finite GSD > 0 in cm/px (whether the vehicle can fly it is MissionConfig's check)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a GSD in cm/px, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite GSD > 0 cm/px, got {text!r}")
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
    if not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected four finite numbers X0,Y0,X1,Y1 (metres), got {text!r}")
    return values  # type: ignore[return-value]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m sim.run", description="Fly an adaptive UAV mapping mission in PyBullet.")
    ap.add_argument("--strategy", required=True, choices=STRATEGY_NAMES, help="path planning strategy")
    ap.add_argument("--gsd", type=parse_gsd, default=None, help="lawnmower GSD in cm/px (default: the highest level)")
    ap.add_argument("--field", default=None,
                    help="mission field: a field folder, a WeedMap folder, or synthetic:SEED[:WxH] (default synthetic:SEED)")
    ap.add_argument("--init-field", default=DEFAULT_INIT_FIELD_SPEC,
                    help=f"labelled field for the offline initialisation (default {DEFAULT_INIT_FIELD_SPEC})")
    ap.add_argument("--gsd-levels", type=_levels, default=DEFAULT_GSD_LEVELS_CM,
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
    ap.add_argument("--out", type=Path, default=None,
                    help="output folder for results.json, figures and telemetry (replaced as a whole by a complete set)")
    ap.add_argument("--video", type=Path, default=None, help="write an H.264 mp4 of the mission")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


# ------------------------------------------------------------------------------ interrupts


class Interrupted(BaseException):
    """SIGINT or SIGTERM, raised in the main thread so that every cleanup runs on the way out
    (a BaseException, like KeyboardInterrupt, so no `except Exception` swallows it)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@contextmanager
def interrupts_raise() -> Iterator[None]:
    """While the run lasts, SIGINT and SIGTERM raise Interrupted in the main thread; a second
    signal while the run cleans up is ignored (the cleanup takes a moment and must finish).
    The previous handlers come back afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield  # signal handlers can only be set from the main thread; KeyboardInterrupt still works
        return
    received: list[int] = []

    def handler(signum: int, frame) -> None:
        if not received:
            received.append(signum)
            raise Interrupted(signum)

    previous = {s: signal.signal(s, handler) for s in INTERRUPT_SIGNALS}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


@dataclass
class RunState:
    """Where the run is and what it has written, for the one line an interrupt prints."""

    out: Path | None = None
    previous_set: bool = False  # --out held a complete earlier run when this one started
    mission: object | None = None  # the Mission, once built: its stage says where it is
    stage: str | None = None  # after the mission: writing the outputs, or done
    images: int = 0
    planned: int = 0
    staged: bool = False  # partial outputs existed (a video temporary, files in the staging folder)
    written: bool = False  # the output set was renamed into place

    def where(self) -> str:
        if self.stage is not None:
            return self.stage
        if self.mission is None:
            return "while checking the inputs"
        from sim.mission.conductor import FLIGHT_STAGE  # loaded already, with the mission

        if self.mission.stage == FLIGHT_STAGE:
            return f"{FLIGHT_STAGE} after {self.images} of {self.planned} images"
        return self.mission.stage

    def kept(self) -> str:
        if self.written:
            return f"the outputs in {self.out} are complete"
        removed = " (the partial outputs were removed)" if self.staged else ""
        if self.out is None:
            return f"no results were written{removed}"
        if self.previous_set:
            return f"{self.out} still holds the previous run's complete outputs{removed}"
        return f"no results were written to {self.out}{removed}"

    def interrupted(self, signum: int) -> str:
        name = signal.Signals(signum).name
        return f"interrupted by {name} {self.where()}; {self.kept()}; the caches are safe"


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
        weights=args.weights, eval_region_m=args.eval_region, price_scale=args.price_scale,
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
