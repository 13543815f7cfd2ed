"""Train ERFNet on rendered pairs: fresh, further from earlier weights, or resumed (perception.training.train).

    python -m sim train --data DIR [--val DIR] --out WEIGHTS [--init-weights W | --resume] ...
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from perception.training.train import train
from perception.weights import DEFAULT_WEIGHTS


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m sim train", description="Train ERFNet on rendered pairs.")
    p.add_argument("--data", type=Path, required=True, help="training renders (python -m sim train-data)")
    p.add_argument("--val", type=Path, default=None, help="validation renders (--split val)")
    p.add_argument("--out", type=Path, default=DEFAULT_WEIGHTS, help="weights file to write (metadata beside)")
    p.add_argument("--checkpoint", type=Path, default=Path("runs/erfnet/checkpoint.pt"),
                   help="checkpoint file, saved every --checkpoint-every steps (default runs/erfnet/checkpoint.pt)")
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--weight-decay", type=float, default=1e-4)
    p.add_argument("--crop", type=int, default=240)
    p.add_argument("--checkpoint-every", type=int, default=200, help="steps")
    p.add_argument("--val-every", type=int, default=600, help="steps (0: only at the end)")
    p.add_argument("--time-budget-min", type=float, default=None, help="stop cleanly after this many minutes")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--init-weights", type=Path, default=None,
                   help="start from these weights (fresh optimiser and schedule); the metadata keeps their lineage")
    p.add_argument("--class-weight-power", type=float, default=1.0,
                   help="raise the ENet class weights to this power (0: unweighted cross-entropy)")
    p.add_argument("--weed-focus", type=float, default=0.0,
                   help="fraction of crops placed on a weed pixel (0-1)")
    p.add_argument("--precision", default="auto", choices=("auto", "bf16", "fp32"))
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: all cores)")
    p.add_argument("--workers", type=int, default=1, help="data loader processes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-steps", type=int, default=None, help="stop after this many steps (tests, smoke runs)")
    args = p.parse_args(argv)
    for name in ("epochs", "batch_size", "crop", "checkpoint_every"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    if args.crop % 8:
        p.error("--crop must be a multiple of 8")
    if not (0.0 <= args.weed_focus <= 1.0):
        p.error("--weed-focus must be in [0, 1]")
    if not (0.0 <= args.class_weight_power <= 2.0):
        p.error("--class-weight-power must be in [0, 2]")
    if args.resume and args.init_weights is not None:
        p.error("--resume and --init-weights exclude each other (resume continues a checkpoint)")
    if not (args.lr > 0):
        p.error("--lr must be > 0")
    return args


def main(argv: list[str] | None = None) -> int:
    meta = train(parse_args(argv))
    print(json.dumps({"out": "ok", "steps": meta["steps"], "epochs": meta["epochs"], "val_miou_per_gsd_bin": meta["val_miou_per_gsd_bin"]},
                     allow_nan=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
