"""`python -m sim bench`: run the stage benchmarks in order; the last line printed is one JSON object.

The machine comes first: cpu_model, cpu_flags (those of sim.core.machine.CPU_FLAGS it has)
and threads (the CPUs this process may use); a speed figure is worth little without them.
The process's peak resident memory is added at the end (the default field, its PyBullet ground,
the flight and the network all live in this one process, as in a mission).
"""
from __future__ import annotations

import argparse
import json
import platform
import resource
import sys
import time

STAGES = ("fields", "render", "flight", "segment", "decision", "envs", "mission", "mission-long", "agreement")
DEFAULT_SKIP = ("mission-long", "agreement")


def peak_rss_mb() -> float:
    """Peak resident set size of this process (Linux reports ru_maxrss in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_stage(name: str) -> dict:
    """One stage's numbers (imports happen here, so a skipped stage costs nothing)."""
    if name == "fields":
        from sim.bench.fields import bench_fields

        return bench_fields()
    if name == "render":
        from sim.bench.render import bench_render
        from sim.world.field_io import DEFAULT_FIELD_SPEC, resolve_field

        return bench_render(resolve_field(DEFAULT_FIELD_SPEC))  # the default field, as a mission renders it
    if name == "flight":
        from sim.bench.flight import bench_flight

        return bench_flight()
    if name == "segment":
        from sim.bench.segment import bench_segment

        return bench_segment()
    if name == "decision":
        from sim.bench.decision import bench_decision

        return bench_decision()
    if name == "envs":
        from sim.bench.envs import bench_envs

        return bench_envs()
    if name == "agreement":
        from sim.bench.replay_agreement import agreement

        return {"replay_agreement": agreement("synthetic:11:30x20", "synthetic:1", log=lambda m: print(m, file=sys.stderr))}
    if name == "mission":
        from sim.bench.mission import SHORT, bench_mission

        return bench_mission(SHORT, "mission")
    if name == "mission-long":
        from sim.bench.mission import LONG, bench_mission

        return bench_mission(LONG, "mission_long")
    raise ValueError(f"unknown stage {name!r}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim bench", description=__doc__.splitlines()[0])
    parser.add_argument("--skip", default=",".join(DEFAULT_SKIP),
                        help=f"comma-separated stages to skip, of {','.join(STAGES)} (default: {','.join(DEFAULT_SKIP)})")
    parser.add_argument("--only", default="", help="comma-separated stages to run (overrides --skip)")
    args = parser.parse_args(argv)
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    only = {s.strip() for s in args.only.split(",") if s.strip()}
    if only - set(STAGES):
        parser.error(f"--only: unknown stage(s) {sorted(only - set(STAGES))}; expected some of {', '.join(STAGES)}")
    if only:
        skip = set(STAGES) - only
    unknown = skip - set(STAGES)
    if unknown:
        parser.error(f"--skip: unknown stage(s) {sorted(unknown)}; expected some of {', '.join(STAGES)}")

    from sim.core.machine import cpu_flags, cpu_model, read_cpuinfo
    from sim.core.threads import available_cpus

    info = read_cpuinfo()
    results: dict[str, object] = {"machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
                                  "cpu_model": cpu_model(info), "cpu_flags": cpu_flags(info),
                                  "threads": available_cpus()}
    started = time.perf_counter()
    for stage in STAGES:
        if stage in skip:
            continue
        part = run_stage(stage)
        results.update(part)
        print(f"{stage}: {part}", file=sys.stderr)
    from sim.bench.mission import stage_floor

    results.update(stage_floor(results))
    results["peak_rss_mb"] = round(peak_rss_mb(), 1)
    results["bench_wall_s"] = round(time.perf_counter() - started, 2)
    print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
