"""`python -m sim rl-eval --model DIR/model.zip --protocol P --out EXP`: fly the learned policy on a
protocol's test fields with the full simulator and add its rows to the experiment in EXP (run
the protocol with `python -m sim experiments` first, into the same EXP): runs.jsonl, summary.md
and the figures are rewritten with the policy beside the lawnmowers and the rules."""
from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim rl-eval", description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, required=True, help="model.zip of python -m sim rl-train")
    ap.add_argument("--protocol", required=True, help="a built-in protocol or a protocol file")
    ap.add_argument("--out", type=Path, required=True, help="the experiment's folder")
    ap.add_argument("--seeds", default=None, help="comma-separated seeds replacing the protocol's (as for experiments)")
    args = ap.parse_args(argv)
    if importlib.util.find_spec("stable_baselines3") is None:
        print("error: the learned baseline needs stable-baselines3: pip install '.[rl]'", file=sys.stderr)
        return 2
    from sim.experiments.protocol import get_protocol, parse_seeds, with_seeds

    try:
        if not args.model.is_file() or not args.model.with_suffix(".json").is_file():
            raise ValueError(f"--model {args.model}: expected a model.zip with its model.json beside it")
        protocol = get_protocol(args.protocol)
        if args.seeds:
            protocol = with_seeds(protocol, parse_seeds(args.seeds))
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from sim.core.io import atomic_path
    from sim.experiments.figures import write_figures
    from sim.experiments.rows import RunRow
    from sim.experiments.runner import RUNS_FILE, write_rows
    from sim.experiments.summary import SUMMARY_FILE, summary_markdown
    from sim.rl.evaluate import RUN_NAME, evaluate

    new = evaluate(args.model, protocol, args.out, log=lambda m: print(m, file=sys.stderr))
    path = args.out / RUNS_FILE
    old = [RunRow.from_dict(json.loads(line)) for line in path.read_text().splitlines()] if path.is_file() else []
    rows = [r for r in old if r.run != RUN_NAME] + new
    write_rows(path, rows)
    with atomic_path(args.out / SUMMARY_FILE) as tmp:
        tmp.write_text(summary_markdown(protocol.name, rows, protocol.compute_time_s))
    write_figures(rows, args.out)
    print(f"rl-eval: {len(new)} runs of {RUN_NAME} added to {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
