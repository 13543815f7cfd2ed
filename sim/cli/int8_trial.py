"""`python -m sim int8-trial`: int8 ERFNet against the float paths (sim.bench.int8): speed, label
agreement and per-GSD-bin mIoU on a held-out field, and the verdict; the last line is one JSON object."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _at_least(name: str, lo: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected an integer, got {text!r}") from None
        if value < lo:
            raise argparse.ArgumentTypeError(f"{name}: expected at least {lo}, got {value}")
        return value
    return parse


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim int8-trial", description=__doc__.splitlines()[0])
    p.add_argument("--weights", type=Path, default=None, help="ERFNet weights (default: the shipped RGB weights)")
    p.add_argument("--calib", type=_at_least("--calib", 1), default=32, help="calibration renders of the training fields (default 32)")
    p.add_argument("--per-gsd", type=_at_least("--per-gsd", 1), default=16, help="held-out renders per GSD (1, 2, 3 cm/px; default 16)")
    p.add_argument("--repeats", type=_at_least("--repeats", 1), default=8, help="timed images per path, interleaved (default 8)")
    p.add_argument("--threads", type=_at_least("--threads", 1), default=2, help="torch threads for every path (default 2)")
    p.add_argument("--renderer", default="auto", choices=("auto", "egl", "tiny"))
    p.add_argument("--backend", default="x86", choices=("x86", "onednn", "fbgemm"), help="quantised engine (default x86)")
    p.add_argument("--keep-float", default="", help="comma-separated ERFNet modules kept fp32 (e.g. decoder.output_conv)")
    args = p.parse_args(argv)
    from perception.quantise import backend_available

    if not backend_available(args.backend):
        print(f"int8-trial: this torch has no {args.backend!r} quantised engine or FX quantisation", file=sys.stderr)
        return 2
    from perception.erfnet import ERFNet
    from sim.bench.int8 import run_trial

    keep_float = [n.strip() for n in args.keep_float.split(",") if n.strip()]
    modules = dict(ERFNet().named_modules())  # the names quantise_core takes
    unknown = [n for n in keep_float if n not in modules]
    if unknown:
        p.error(f"argument --keep-float: not modules of ERFNet: {', '.join(unknown)} (e.g. decoder.output_conv)")
    out = run_trial(args.weights, args.calib, args.per_gsd, args.repeats, args.threads, args.renderer, keep_float, args.backend,
                    log=lambda s: print(s, file=sys.stderr, flush=True))
    for b in out["miou_fp32"]:
        print(f"GSD {b} cm/px: mIoU fp32 {out['miou_fp32'][b]:.4f}  int8 {out['miou_int8'].get(b, float('nan')):.4f}")
    ms = out["ms"]
    print(f"{out['best_float']} {ms[out['best_float']]:.0f} ms, int8 {ms['int8']:.0f} ms per image: "
          f"{out['speedup']:.2f}x; pixel agreement {out['pixel_agreement']:.2%}")
    print("verdict: ship int8" if out["ship"] else "verdict: do not ship int8 (" + "; ".join(out["failures"]) + ")")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
