"""Render ERFNet training / validation pairs with the simulator's camera (perception.training.dataset).

    python -m sim train-data --out DIR [--split train|val|calib|weedmap-train|weedmap-val]
                             [--per-field N] [--gsd-range LO,HI] [--seed S]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from perception.training.dataset import (
    GSD_RANGE_M,
    GSD_SAMPLINGS,
    SUMMARY,
    VAL_GSDS_M,
    default_sources,
    generate_dataset,
    weedmap_sources,
)


def parse_gsd_range_cm(text: str) -> tuple[float, float]:
    """'LO,HI' in cm/px -> (lo, hi) in m/px, for argparse."""
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO,HI in cm/px (e.g. 1,3.5), got {text!r}") from None
    if not (0 < lo <= hi):
        raise argparse.ArgumentTypeError(f"expected 0 < LO <= HI, got {text!r}")
    return lo / 100.0, hi / 100.0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim train-data", description="Render ERFNet training / validation pairs.")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--split", choices=("train", "val", "calib", "weedmap-train", "weedmap-val"), default="train",
                   help="train: the training fields; val: held-out fields at fixed GSDs; calib: a third procedural "
                        "field at fixed GSDs; weedmap-train / weedmap-val: the CIR network's WeedMap fields")
    p.add_argument("--per-field", type=int, default=1200, help="renders per field")
    p.add_argument("--real", type=Path, action="append", default=None, help="real field folder(s) (default: potato-north when present)")
    p.add_argument("--no-real", action="store_true", help="procedural fields only")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--renderer", default="auto", choices=("auto", "egl", "tiny"))
    p.add_argument("--time-budget-min", type=float, default=None)
    p.add_argument("--gsd-range", type=parse_gsd_range_cm, default=GSD_RANGE_M, metavar="LO,HI",
                   help=f"training GSD range in cm/px (default {GSD_RANGE_M[0] * 100:g},{GSD_RANGE_M[1] * 100:g}; "
                        "WeedMap's source is 1 cm/px, so a range starting at 1 never magnifies it)")
    p.add_argument("--gsd-sampling", choices=GSD_SAMPLINGS, default="uniform",
                   help="how training GSDs are drawn in the range: uniform, or uniform in log GSD (more fine images)")
    args = p.parse_args(argv)
    if args.split.startswith("weedmap-"):
        sources = weedmap_sources(args.split.split("-", 1)[1])
    else:
        sources = default_sources(args.split, [] if args.no_real else args.real)
    manifest = generate_dataset(
        args.out,
        sources,
        args.per_field,
        gsds=VAL_GSDS_M if args.split in ("val", "calib", "weedmap-val") else None,
        gsd_range=args.gsd_range,
        gsd_sampling=args.gsd_sampling,
        seed=args.seed,
        renderer=args.renderer,
        time_budget_s=None if args.time_budget_min is None else 60.0 * args.time_budget_min,
    )
    summary = json.loads((manifest.parent / SUMMARY).read_text())
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
