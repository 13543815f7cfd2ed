"""Choose a network's context pass on validation renders and record it with the weights
(perception.training.context_choice).

    python -m sim context-pass --weights W --val DIR --out W2 [--gsds 2,2.5,3] [--shares 0.33,0.5,0.67]

Every pair of context GSD and share of the shrunk pass is scored on the renders of DIR (python -m
sim train-data --split ..., fields the weights were not trained on) by the mean pooled mIoU over
the 1-3 cm/px bins; the best is written into W2's metadata (W2 may be W: then only the metadata is
rewritten) if it beats the single pass by at least --min-gain, else none. The table goes to stderr,
one JSON object to stdout.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path


def parse_floats(text: str, what: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError(f"{what}: expected at least one number, got {text!r}")
    return values


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim context-pass", description=__doc__.split("\n\n")[0])
    p.add_argument("--weights", type=Path, required=True, help="weights to choose a context pass for")
    p.add_argument("--val", type=Path, required=True, help="validation renders (python -m sim train-data)")
    p.add_argument("--out", type=Path, required=True, help="weights to write with the chosen pass in their metadata")
    p.add_argument("--gsds", type=lambda t: parse_floats(t, "--gsds"), default=[2.0, 2.5, 3.0],
                   help="candidate context GSDs, cm/px (default 2,2.5,3)")
    p.add_argument("--shares", type=lambda t: parse_floats(t, "--shares"), default=[0.33, 0.5, 0.67],
                   help="candidate shares of the shrunk pass in the average, each in (0, 1) (default 0.33,0.5,0.67)")
    p.add_argument("--min-gain", type=float, default=0.005,
                   help="the score the best pass must add to the single pass's to be recorded (default 0.005: "
                        "a 0.5 cm GSD bin of 30 renders moves by more between validations of one network)")
    p.add_argument("--precision", default="fp32", choices=("auto", "bf16", "fp32"))
    args = p.parse_args(argv)

    from perception.context_pass import METADATA_KEY, ContextPass
    from perception.inference import Segmenter
    from perception.training.context_choice import best, score_candidates
    from perception.training.dataset import load_pair, read_manifest
    from perception.weights import load_metadata, metadata_path
    from sim.core.io import atomic_path, to_json

    try:
        contexts = [ContextPass(g / 100.0, s) for g in args.gsds for s in args.shares]
        records = read_manifest(args.val)
        meta = load_metadata(args.weights)
        seg = Segmenter(args.weights, precision=args.precision, context_pass="off")
        seen = sorted({r["field"] for r in records} & set(meta.get("training_fields", [])))
        if seen:
            raise ValueError(f"--val {args.val}: renders of {', '.join(seen)}, which the weights were trained on; "
                             "choose the context pass on fields they never saw")
    except (FileNotFoundError, ValueError) as exc:
        print(f"context-pass: {exc}", file=sys.stderr)
        return 2

    def samples():
        for rec in records:
            rgb, labels = load_pair(args.val, rec)
            yield rec["field"], float(rec["gsd_m"]), rgb, labels

    candidates = score_candidates(seg.probabilities, samples(), contexts)
    for c in candidates:
        curve = " ".join(f"{b}:{v:.3f}" for bins in c.curve().values() for b, v in bins.items())
        print(f"{c.context.describe() if c.context else 'single pass':40s} score {c.score:.4f}  {curve}", file=sys.stderr)
    chosen = best(candidates[1:])  # the best context pass, against the single pass
    if chosen.score < candidates[0].score + args.min_gain:
        print(f"the best context pass adds {chosen.score - candidates[0].score:+.4f} to the single pass's score, "
              f"less than --min-gain {args.min_gain}: none is recorded", file=sys.stderr)
        chosen = candidates[0]
    fields = sorted({r["field"] for r in records})
    record = None
    if chosen.context is not None:
        record = {**chosen.context.to_record(), "chosen_on": fields,
                  "criterion": f"mean pooled validation mIoU over the 1-3 cm/px bins, at least {args.min_gain} "
                               "above the single pass's",
                  "val_miou_per_gsd_bin": chosen.curve(), "single_pass_val_miou_per_gsd_bin": candidates[0].curve(),
                  "score": round(chosen.score, 4), "single_pass_score": round(candidates[0].score, 4),
                  "candidates": [{**c.context.to_record(), "score": round(c.score, 4)} for c in candidates[1:]]}
    new_meta = {k: v for k, v in meta.items() if k != METADATA_KEY}
    if record is not None:
        new_meta[METADATA_KEY] = record
    if args.out.resolve() != args.weights.resolve():
        with atomic_path(args.out) as tmp:
            shutil.copyfile(args.weights, tmp)
    with atomic_path(metadata_path(args.out)) as tmp:
        tmp.write_text(to_json(new_meta))
    print(json.dumps({"weights": str(args.out), "context_pass": record}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
