"""`python -m sim.bench`: speed and memory of every stage, last line one JSON object.

Each stage exposes its own benchmark function; this module only runs them in order and adds
the process's peak resident memory (the default field, its PyBullet ground, the flight and the
network all live in this one process, as in a mission).
"""
from __future__ import annotations

import argparse
import json
import platform
import resource
import sys
import time


def peak_rss_mb() -> float:
    """Peak resident set size of this process (Linux reports ru_maxrss in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.bench", description=__doc__.splitlines()[0])
    parser.add_argument("--skip", default="", help="comma-separated stages to skip: fields,render,flight,segment")
    args = parser.parse_args(argv)
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    unknown = skip - {"fields", "render", "flight", "segment"}
    if unknown:
        parser.error(f"--skip: unknown stage(s) {sorted(unknown)}; expected fields, render, flight, segment")

    results: dict[str, object] = {"machine": f"{platform.machine()} {platform.processor() or ''}".strip()}
    started = time.perf_counter()
    field = None
    if "fields" not in skip:
        from sim.world.procedural import benchmark_fields

        part = benchmark_fields()
        results.update(part)
        print(f"fields: {part}", file=sys.stderr)
    if "render" not in skip:
        from sim.world.field_io import DEFAULT_FIELD_SPEC, resolve_field
        from sim.world.world import benchmark_render

        field = resolve_field(DEFAULT_FIELD_SPEC)  # the default field, as a mission renders it
        part = benchmark_render(field)
        results.update(part)
        print(f"render: {part}", file=sys.stderr)
    del field
    if "flight" not in skip:
        from sim.flight import benchmark_flight

        part = benchmark_flight()
        results.update(part)
        print(f"flight: {part}", file=sys.stderr)
    if "segment" not in skip:
        from perception.inference import benchmark_segment

        part = benchmark_segment()
        results.update(part)
        print(f"segment: {part}", file=sys.stderr)
    results["peak_rss_mb"] = round(peak_rss_mb(), 1)
    results["bench_wall_s"] = round(time.perf_counter() - started, 2)
    print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
