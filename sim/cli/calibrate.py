"""Per-class logit offsets fitted on a calibration field and folded into the weights (perception.training.calibrate).

    python -m sim calibrate --weights W --data DIR --out W2        (one offset vector)
    python -m sim calibrate --weights W --per-gsd-bin --out W2     (offsets per GSD bin, diagnosis only)
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from perception.training.calibrate import calibrate, calibrate_per_gsd


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim calibrate", description=__doc__.split("\n\n")[0])
    p.add_argument("--weights", type=Path, required=True, help="uncalibrated weights (from python -m sim train)")
    p.add_argument("--data", type=Path, default=None, help="calibration renders (python -m sim train-data --split calib)")
    p.add_argument("--out", type=Path, required=True, help="calibrated weights to write (metadata beside)")
    p.add_argument("--stride", type=int, default=2, help="use every N-th pixel on each axis")
    p.add_argument("--val", type=Path, default=None, help="validation renders to score the calibrated weights on (metadata)")
    p.add_argument("--per-gsd-bin", action="store_true",
                   help="instead: fit offsets per GSD bin on renders of the weights' training fields (no --data)")
    p.add_argument("--gsds", default="1,1.5,2,2.5,3", help="with --per-gsd-bin: GSDs (cm/px) to render and fit")
    p.add_argument("--per-bin", type=int, default=12, help="with --per-gsd-bin: renders per GSD and training field")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--renderer", default="auto", choices=("auto", "egl", "tiny"))
    args = p.parse_args(argv)
    if args.stride < 1:
        p.error("--stride must be >= 1")
    if args.per_gsd_bin == (args.data is not None):
        p.error("give --data (one offset vector) or --per-gsd-bin (offsets per GSD bin), exactly one")
    try:
        if args.per_gsd_bin:
            gsds = [float(g) / 100.0 for g in args.gsds.split(",") if g.strip()]
            record = calibrate_per_gsd(args.weights, args.out, gsds, args.per_bin, args.stride, args.seed, args.renderer)
        else:
            record = calibrate(args.weights, args.data, args.out, args.stride, args.val)
    except (FileNotFoundError, ValueError) as exc:
        print(f"calibrate: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(record))
    return 0


if __name__ == "__main__":
    sys.exit(main())
