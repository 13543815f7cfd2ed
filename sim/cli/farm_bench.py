"""`python -m sim farm-bench`: painting a farm field cold, and reading it back from its tiles
(sim.bench.farm); with --capture-by-area, capture ms and peak memory on farm fields of 0.24 to
9 ha (sim.bench.capture_area).  Prints one JSON object.

    python -m sim farm-bench --capture-by-area [--areas SPEC,SPEC,...] [--renderer tiny] [--full] [--ground stream]
"""
from __future__ import annotations

import argparse
import json
import shutil
import tempfile

from sim.bench.farm import bench_farm
from sim.world.field_io import is_farm_spec


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim farm-bench", description=__doc__.splitlines()[0])
    p.add_argument("--field", default="synthetic:7:300x300:farm", help="a farm field spec (default synthetic:7:300x300:farm)")
    p.add_argument("--workers", type=int, default=2, help="painting processes (default 2)")
    p.add_argument("--cache", default=None, help="cache folder to paint into and keep (default: a temporary folder, deleted)")
    p.add_argument("--capture-by-area", action="store_true",
                   help="measure capture ms and peak RSS on farm fields of 0.24, 1, 4 and 9 ha instead (uses --cache or $UAVSIM_CACHE)")
    p.add_argument("--areas", default=None, help="--capture-by-area: comma-separated farm specs (default 60x40, 100x100, 200x200, 300x300, seed 5)")
    p.add_argument("--renderer", default="tiny", choices=("tiny", "egl", "auto"), help="--capture-by-area: renderer (default tiny)")
    p.add_argument("--ground", default="auto", choices=("auto", "stream", "tiles"), help="--capture-by-area: ground (default auto: streamed)")
    p.add_argument("--captures", type=int, default=40, help="--capture-by-area: captures per field, a lawnmower stretch (default 40)")
    p.add_argument("--full", action="store_true", help="--capture-by-area: every pose of each field's lawnmower")
    args = p.parse_args(argv)
    if args.capture_by_area:
        from sim.bench.capture_area import AREAS, capture_by_area

        if args.captures < 1:
            p.error(f"argument --captures: expected at least 1, got {args.captures}")
        specs = tuple(s for s in args.areas.split(",") if s) if args.areas else AREAS
        for spec in specs:
            if not is_farm_spec(spec):
                p.error(f"argument --areas: {spec!r} is not a farm field spec (synthetic:SEED[:WxH]:farm[-wNN])")
        out = capture_by_area(specs, args.renderer, 3.0, args.captures, args.full, args.ground, args.cache)
        print(json.dumps(out))
        return 0
    if args.workers < 1:
        p.error(f"argument --workers: expected at least 1, got {args.workers}")
    try:
        if not is_farm_spec(args.field):
            p.error(f"argument --field: {args.field!r} is not a farm field spec (synthetic:SEED[:WxH]:farm[-wNN])")
    except (OSError, ValueError) as exc:
        p.error(f"argument --field: {exc}")
    tmp = None
    cache = args.cache
    if cache is None:
        tmp = tempfile.mkdtemp(prefix="uavsim-farm-bench-")
        cache = tmp
    try:
        out = bench_farm(args.field, args.workers, cache)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
