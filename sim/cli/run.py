"""`python -m sim run` (or `python -m sim.run`): fly one mission and write its results.

Example: python -m sim.run --strategy adaptive --out runs/adaptive --video runs/adaptive/mission.mp4

The flags are MissionConfig's settings (sim.mission.config), one per field. Every input is
checked before anything expensive loads: each value by argparse with its setting's own check,
the values together by MissionConfig, the output folder and the video path, the field specs, the weights; what needs a
field (the eval region, the size of the plan) as soon as that field is loaded, before the network,
the world and the flight. A bad input prints one message naming the option or file.

Exit status: 0 completed, 1 an unexpected failure (e.g. the disk filled while writing), 2 bad
input, 3 the flight diverged (what was flown is saved), 130 interrupted by SIGINT (Ctrl-C), 143
by SIGTERM. An interrupt prints one line saying where the run stopped and what was kept, and
leaves no partial output: the output folder is replaced as a whole only when the new set is
complete (sim.mission.output_set).
"""
from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from sim.cli.interrupts import Interrupted, RunState, interrupts_raise
from sim.mission.config import ConfigError, MissionConfig, flag_of, parse_setting, settings
from sim.world.field_io import check_field_spec

EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3
EXIT_SIGNAL_BASE = 128
"""An interrupted run exits 128 + the signal's number, like a shell: 130 for SIGINT, 143 for SIGTERM."""


def argument_type(name: str):
    """Text -> the setting's checked value (parse_setting), or an argparse error saying what was expected."""
    def convert(text: str):
        try:
            return parse_setting(name, text)
        except ConfigError as exc:
            raise argparse.ArgumentTypeError(exc.detail) from None

    return convert


def add_mission_arguments(ap: argparse.ArgumentParser, required: tuple[str, ...] = (),
                          only: tuple[str, ...] | None = None) -> None:
    """One flag per MissionConfig field (sim.mission.config.settings), or per field of `only`;
    only the flags given on the command line become settings (mission_overrides)."""
    for name, spec in settings().items():
        if only is None or name in only:
            ap.add_argument(flag_of(name), dest=name, type=argument_type(name), default=argparse.SUPPRESS,
                            required=name in required, metavar=spec.metavar, help=spec.help)


def mission_overrides(args: argparse.Namespace) -> dict:
    """The MissionConfig fields the command line set."""
    return {name: getattr(args, name) for name in settings() if hasattr(args, name)}


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m sim run", description="Fly an adaptive UAV mapping mission in PyBullet.")
    add_mission_arguments(ap, required=("strategy",))
    ap.add_argument("--out", type=Path, default=None,
                    help="output folder for results.json, figures and telemetry (replaced as a whole by a complete set)")
    ap.add_argument("--video", type=Path, default=None, help="write an H.264 mp4 of the mission")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


# ------------------------------------------------------------------------------ checks and run


def check_inputs(args: argparse.Namespace) -> MissionConfig:
    """Everything that can be checked without loading a field: the options, the output folder,
    the video path, the field specs and the weights. ValueError / FileNotFoundError name the option."""
    from sim.mission.output_set import OutputSet

    if args.out is not None:
        OutputSet.check(args.out, "--out")
    if args.video is not None:
        check_video_path(args.video, args.out)
    config = MissionConfig(**mission_overrides(args))
    specs = [("--field", config.field_spec)] + ([("--init-field", config.init_field)] if config.adaptive else [])
    for option, spec in specs:
        _named(option, check_field_spec, spec)
    from perception.precision import env_precision

    env_precision()  # a bad $UAVSIM_PRECISION is an error before anything is loaded
    if config.device == "cuda":
        from perception.inference import resolve_device

        _named("--device", resolve_device, "cuda")
    if config.weights is not None:
        from perception.weights import load_weights

        _named("--weights", load_weights, config.weights)  # readable, ERFNet's keys and shapes, finite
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
    from sim.core.paths import check_output_file_path, resolve_path
    from sim.mission.output_set import check_creatable

    resolve_path(video, "--video")  # a symbolic link loop: a message, not a traceback
    if video.suffix.lower() != ".mp4":
        raise ValueError(f"--video: expected a .mp4 file name, got {video}")
    if video.is_dir():
        raise ValueError(f"--video {video}: is a folder (expected a .mp4 file name)")
    if out is not None and video.resolve() == out.resolve():
        raise ValueError(f"--video {video}: is the --out folder itself (expected a .mp4 file inside or beside it)")
    if _inside(video, out):
        return  # written into the output set's staging folder, checked with --out
    check_output_file_path(video, "--video")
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
        from sim.mission.output_set import OutputSet

        state.previous_set = args.out is not None and OutputSet(args.out).complete()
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


BAR_FORMAT = "{desc}: {n_fmt}/{total_fmt} waypoints |{bar}| {elapsed} elapsed, {remaining} left{postfix}"
"""The mission's progress: waypoints reached of those planned (descents add to both), wall time
spent and left (tqdm's rate), and the mission time flown and left (mission_time_left)."""


def mission_time_left(done: int, total: int, mission_s: float) -> str:
    """The progress bar's mission-time note: flown so far and the time the remaining waypoints
    take at the mean time per waypoint so far (descents not yet decided are not foreseen)."""
    if done <= 0:
        return f"mission {mission_s:.0f} s"
    left = max(0, total - done) * mission_s / done
    return f"mission {mission_s:.0f} s, ~{left:.0f} s left"


def _fly(mission, args, state: RunState) -> int:
    """The mission inside the output set: its staging folder (beside --out) receives the outputs
    and the video when that lies inside --out; it replaces --out only when complete."""
    from tqdm import tqdm

    from sim.mission.output_set import OutputSet
    from sim.mission.results import MissionSummary

    bar = None if args.no_progress else tqdm(total=0, unit="wp", desc="mission", file=sys.stderr, bar_format=BAR_FORMAT)

    def progress(done: int, total: int) -> None:
        state.images, state.planned = done, total
        if bar is not None:
            bar.total = total
            if done > 0:
                bar.set_postfix_str(mission_time_left(done, total, mission.time_s), refresh=False)
            bar.update(done - bar.n)

    mission.progress = progress
    try:
        if args.out is not None:
            outputs = OutputSet(args.out)
            with outputs.staging() as staging:
                result = _fly_and_write(mission, args, state, outputs, staging)
        else:
            result = _fly_and_write(mission, args, state, None, None)
        state.written, state.stage = args.out is not None, "after the outputs were written"
    except RuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        if bar is not None:
            bar.close()
    summary = MissionSummary.from_result(result)
    if args.out is not None:
        print(f"wrote {OutputSet(args.out).results_path}", file=sys.stderr)
    t = summary.time_s
    from sim.core.objective import OBJECTIVE_NAMES

    objective = "" if summary.objective == "miou" else f", {OBJECTIVE_NAMES[summary.objective]} {summary.score:.3f}"
    print(f"{summary.strategy} on {summary.field}: mIoU {summary.miou:.3f} "
          f"(crop/weed {summary.miou_interest:.3f}{objective}), mission {t.total:.1f} s "
          f"(flight {t.flight:.1f}, segmentation {t.segmentation:.1f}, planning {t.planning:.1f}), "
          f"{summary.images} images, wall {summary.wall_s:.1f} s; status {summary.status}")
    return 0 if result.status == "completed" else EXIT_DIVERGED


def _fly_and_write(mission, args, state: RunState, outputs, staging: Path | None):
    """Fly (recording the video if asked), write the outputs into `staging`, then finish the video:
    it is complete only with the outputs. On any failure or interrupt the video is aborted (its
    temporary file removed) and the exception goes on (the output set then removes the staging folder)."""
    from sim.mission.mission_video import MissionVideo

    video = None
    if args.video is not None:
        inside = staging is not None and _inside(args.video, args.out)
        video = MissionVideo(staging / args.video.resolve().relative_to(args.out.resolve()) if inside else args.video)
        mission.observers.append(video)
        state.staged = True
    try:
        result = mission.run()
        state.stage = "while writing the outputs"
        if outputs is not None:
            state.staged = True
            outputs.write(result, staging)
        if video is not None:
            video.on_finish(result, staging)
    except BaseException:
        if video is not None:
            video.on_abort()
        raise
    return result


if __name__ == "__main__":
    sys.exit(main())
