"""mIoU per GSD bin of a set of weights on fresh renders of held-out fields (perception.training.evaluate).

    python -m sim evaluate --weights W [--fields F,...] [--per-bin N] [--presets classic,patchy]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from perception.training.evaluate import format_table, nan_to_none, render_heldout, score_samples


def main(argv: list[str] | None = None) -> int:
    from perception.inference import Segmenter
    from perception.weights import DEFAULT_WEIGHTS

    p = argparse.ArgumentParser(prog="python -m sim evaluate", description=__doc__.splitlines()[0])
    p.add_argument("--weights", type=Path, default=DEFAULT_WEIGHTS)
    p.add_argument("--per-bin", type=int, default=12, help="renders per GSD bin and field")
    p.add_argument("--no-real", action="store_true", help="skip potato-north even when present")
    p.add_argument("--precision", default="auto", choices=("auto", "bf16", "fp32"))
    p.add_argument("--renderer", default="auto", choices=("auto", "egl", "tiny"))
    p.add_argument("--seed", type=int, default=12345)
    p.add_argument("--presets", default="classic,patchy", help="procedural presets of the held-out seed 201")
    p.add_argument("--fields", default=None,
                   help="comma-separated field folders to evaluate instead (e.g. the WeedMap test fields)")
    p.add_argument("--context-pass", default="weights", choices=("weights", "off"),
                   help="the weights' context pass (perception.context_pass) as their metadata records it, or off")
    args = p.parse_args(argv)
    if args.per_bin < 1:
        p.error("--per-bin must be >= 1")
    t0 = time.perf_counter()
    seg = Segmenter(args.weights, precision=args.precision, context_pass=args.context_pass)
    fields = [Path(f) for f in args.fields.split(",")] if args.fields else None
    presets = tuple(s.strip() for s in args.presets.split(",") if s.strip())

    scores = score_samples(lambda images, gsds: seg.segment(images, gsd_m=gsds), render_heldout(args.per_bin, args.seed, not args.no_real, args.renderer,
                                                   presets, fields), gsd_aware=True)
    print(format_table(scores), file=sys.stderr)
    result = {"weights": str(args.weights), "precision": seg.precision, "per_bin": args.per_bin,
              "context_pass": seg.context.describe() if seg.context else "off",
              "scores": scores, "eval_s": round(time.perf_counter() - t0, 1)}
    print(json.dumps(nan_to_none(result)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
