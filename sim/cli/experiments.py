"""`python -m sim experiments --protocol NAME|FILE --out DIR`: fly a protocol, tabulate it, draw
the paper's figures.

Writes into DIR: one folder per run (a finished one is not flown again: rerun to resume; one whose
results are unreadable or were flown with other settings is flown again), runs.jsonl (a row per
run, rewritten as each run finishes), summary.md and fig_miou_time.png, fig_paths.png,
fig_gsd.png, fig_masks.png. With --workers N > 1 (or --ray-address) the missions are Ray tasks of
N pinned workers; without Ray installed, or with --workers 1, they fly in this process.

Exit status: 0 every run completed, 1 a run failed (its row says why), 2 bad input (one message
naming the option, the protocol file and its key; nothing flown), 130 / 143 interrupted by SIGINT /
SIGTERM (one line; runs.jsonl holds the runs finished so far, a rerun resumes).
"""
from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

from sim.core.signals import EXIT_SIGNAL_BASE, Interrupted, interrupts_raise
from sim.experiments.protocol import builtin_specs, get_protocol, parse_seeds, select, with_seeds

EXIT_FAILED = 1
EXIT_BAD_INPUT = 2


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m sim experiments", description=__doc__.splitlines()[0])
    ap.add_argument("--protocol", required=True,
                    help=f"a built-in protocol ({', '.join(builtin_specs())}) or a .json / .toml protocol file")
    ap.add_argument("--out", type=Path, required=True, help="output folder (runs, runs.jsonl, summary.md, figures)")
    ap.add_argument("--workers", type=int, default=1, help="parallel missions (Ray; default 1: in this process)")
    ap.add_argument("--ray-address", default=None, help="an existing Ray cluster (e.g. ray://head:10001 or auto)")
    ap.add_argument("--only", default="", help="comma-separated run names to fly (e.g. adaptive,lawnmower-3)")
    ap.add_argument("--seeds", default=None, help="comma-separated seeds replacing the protocol's")
    ap.add_argument("--no-progress", action="store_true")
    return ap


def check_ray(workers: int, address: str | None) -> None:
    """Ray must be importable for an address, and its client extra for a ray:// address."""
    if address is None:
        return
    if importlib.util.find_spec("ray") is None:
        raise ValueError(f"--ray-address {address}: Ray is not installed (pip install '.[ray]')")
    if address.startswith("ray://") and importlib.util.find_spec("grpc") is None:
        raise ValueError(f"--ray-address {address}: a ray:// address needs Ray's client (pip install 'ray[client]')")


def checked(args: argparse.Namespace):
    """The protocol's runs and the output folder, or ValueError naming what is wrong (nothing flown)."""
    from sim.core.paths import check_container_folder
    from sim.experiments.figures import FIGURES
    from sim.experiments.runner import RUNS_FILE
    from sim.experiments.summary import SUMMARY_FILE

    if args.workers < 1:
        raise ValueError(f"--workers: expected an integer >= 1, got {args.workers}")
    check_ray(args.workers, args.ray_address)
    protocol = get_protocol(args.protocol)
    if args.seeds:
        protocol = with_seeds(protocol, parse_seeds(args.seeds))
    runs = protocol.runs()
    only = {s.strip() for s in args.only.split(",") if s.strip()}
    specs = select(runs, only)
    if only and not specs:
        names = sorted({r.name for r in runs})
        raise ValueError(f"--only {args.only}: no run of protocol {protocol.name} has this name (its runs: {', '.join(names)})")
    check_container_folder(args.out, "--out", entry_names=(RUNS_FILE, SUMMARY_FILE, *FIGURES))
    args.out.mkdir(parents=True, exist_ok=True)
    return protocol, specs


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        protocol, specs = checked(args)
    except (ValueError, FileNotFoundError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    done: list = []
    with interrupts_raise():
        try:
            return _fly(protocol, specs, args, done)
        except (Interrupted, KeyboardInterrupt) as exc:
            import signal

            from sim.experiments.runner import RUNS_FILE

            signum = exc.signum if isinstance(exc, Interrupted) else signal.SIGINT
            print(f"interrupted by {signal.Signals(signum).name} after {len(done)} of {len(specs)} runs; "
                  f"{args.out / RUNS_FILE} holds the {len(done)} finished; rerun the same command to resume",
                  file=sys.stderr)
            return EXIT_SIGNAL_BASE + signum


def _fly(protocol, specs, args, done: list) -> int:
    from tqdm import tqdm

    from sim.core.io import atomic_path
    from sim.experiments.figures import write_figures
    from sim.experiments.runner import RUNS_FILE, fly_all, ray_available, write_rows
    from sim.experiments.summary import SUMMARY_FILE, summary_markdown

    if (args.workers > 1 or args.ray_address) and not ray_available():
        print("warning: Ray is not installed (pip install '.[ray]'); flying the runs in this process", file=sys.stderr)
    t0 = time.perf_counter()
    bar = tqdm(total=len(specs), unit="run", desc=protocol.name, file=sys.stderr, disable=args.no_progress)
    order = {str(args.out / s.run_dir): k for k, s in enumerate(specs)}

    def progress(row) -> None:
        done.append(row)
        write_rows(args.out / RUNS_FILE, sorted(done, key=lambda r: order[r.run_dir]))  # as each run finishes
        bar.update(1)
        if row.note:
            bar.write(f"run {row.run_dir}: {row.note}", file=sys.stderr)
        if not row.completed:
            bar.write(f"run {row.run_dir}: {row.status}", file=sys.stderr)

    try:
        rows = fly_all(specs, args.out, workers=args.workers, ray_address=args.ray_address, progress=progress)
    finally:
        bar.close()
    write_rows(args.out / RUNS_FILE, rows)
    with atomic_path(args.out / SUMMARY_FILE) as tmp:
        tmp.write_text(summary_markdown(protocol.name, rows, protocol.compute_time_s))
    failures = [r for r in rows if not r.completed]
    figures = write_figures(rows, args.out) if len(failures) < len(rows) else []
    print(f"{protocol.name}: {len(rows)} runs ({len(failures)} failed) in {time.perf_counter() - t0:.0f} s wall; wrote "
          f"{args.out / RUNS_FILE}, {args.out / SUMMARY_FILE} and {len(figures)} figures"
          + ("" if figures else " (no run completed: no figures)"), file=sys.stderr)
    return 0 if not failures else EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
