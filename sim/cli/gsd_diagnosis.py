"""Does a closer look see more? Per-GSD scores and label flips of the same ground at several GSDs.

    python -m sim gsd-diagnosis FIELD [FIELD ...] --out DIR [--gsds 1,1.5,2,2.5,3] [--positions 20]
                                [--weights FILE ...] [--gsd-calibration off|on|compare]
                                [--context-pass weights|off] [--seed 0]

FIELD is a field spec (a reference field name such as weedmap-003, a folder, synthetic:SEED).
Each field is segmented with the shipped weights for its bands unless a --weights file with the
same bands is given. Writes DIR/diagnosis.json (everything), DIR/diagnosis.md (the tables) and
DIR/flips-<field>.png (examples of the largest flip directions). The method is described in
perception.training.diagnose. --gsd-calibration compare scores each field twice, without and
with the weights' per-GSD-bin offsets (python -m sim calibrate --per-gsd-bin), both single-pass.
--context-pass off segments without the weights' context pass (perception.context_pass).
"""
from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path


def _gsds(text: str) -> list[float]:
    try:
        values = sorted({float(v) for v in text.split(",") if v.strip()})
    except ValueError:
        raise argparse.ArgumentTypeError(f"--gsds: comma-separated GSDs in cm/px, got {text!r}") from None
    if len(values) < 2 or values[0] <= 0:
        raise argparse.ArgumentTypeError(f"--gsds: at least two GSDs > 0 cm/px, got {text!r}")
    return [v / 100.0 for v in values]


def _examples(name, shots, preds, per_position, coarse_g, fine_g):
    """Figure rows: the two positions with most pixels of the largest broken direction (coarse right,
    fine wrong) and another with most of the largest fixed direction; crop <-> weed flips first."""
    import numpy as np

    from perception.training.diagnose import pick_examples
    from sim.core.classes import CLASS_NAMES, CROP, WEED

    total = sum(per_position)
    rows, used = [], set()
    for kind, k in (("broken", 2), ("fixed", 1)):
        def candidates(classes, kind=kind):
            return [(t, a, b) for t in classes for a in classes for b in classes
                    if a != b and ((kind == "broken" and a == t) or (kind == "fixed" and b == t)) and total[t, a, b] > 0]

        found = candidates((CROP, WEED)) or candidates(tuple(range(3)))
        if not found:
            continue
        best = max(found, key=lambda d: total[d])
        for i in [j for j in pick_examples(per_position, *best, k=k + len(used)) if j not in used][:k]:
            used.add(i)
            n = int(np.asarray(per_position[i])[best])
            t, a, b = (CLASS_NAMES[v] for v in best)
            title = f"{name} #{i}: {kind}\ntruth {t}: {a} -> {b} ({n} px)"
            rows.append((title, shots[i][coarse_g], preds[i][coarse_g], shots[i][fine_g], preds[i][fine_g]))
    return rows


def _print_tables(path: Path) -> int:
    from perception.training.diagnose import format_comparison, format_markdown
    from sim.core.io import read_json_object

    try:
        data = read_json_object(path, "diagnosis")
    except (FileNotFoundError, ValueError) as exc:
        print(f"gsd-diagnosis: {exc}", file=sys.stderr)
        return 2
    print(format_markdown(data["results"]) + "\n" + format_comparison(data["results"]))
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim gsd-diagnosis", description=__doc__.splitlines()[0])
    p.add_argument("fields", nargs="*", help="field specs (weedmap-003, a folder, synthetic:0, ...)")
    p.add_argument("--out", type=Path, default=None, help="folder for diagnosis.json, diagnosis.md and the figures (required)")
    p.add_argument("--gsds", type=_gsds, default=_gsds("1,1.5,2,2.5,3"), help="GSDs in cm/px (default 1,1.5,2,2.5,3)")
    p.add_argument("--positions", type=int, default=20, help="ground positions per field, each rendered at every GSD")
    p.add_argument("--weights", type=Path, action="append", default=[], help="weights for fields of their bands")
    p.add_argument("--gsd-calibration", choices=("off", "on", "compare"), default="off")
    p.add_argument("--context-pass", choices=("weights", "off"), default="weights",
                   help="the network's context pass as the weights record it (perception.context_pass), or off")
    p.add_argument("--min-labelled", type=float, default=0.5, help="least labelled share of every footprint")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--renderer", default="auto", choices=("auto", "egl", "tiny"))
    p.add_argument("--precision", default="auto", choices=("auto", "bf16", "fp32"))
    p.add_argument("--tables-from", type=Path, default=None, help="only print the tables of a diagnosis.json written before")
    args = p.parse_args(argv)
    if args.tables_from is not None:
        return _print_tables(args.tables_from)
    if args.positions < 1:
        p.error("--positions must be >= 1")

    import numpy as np

    from perception.inference import Segmenter
    from perception.training.diagnose import (
        diagnose,
        flip_figure,
        format_comparison,
        format_markdown,
        paired_poses,
        predict_paired,
        render_paired,
    )
    from perception.training.gsd_bias import GsdCalibratedSegmenter
    from perception.weights import load_metadata, weights_bands, weights_for_bands
    from sim.core.camera import CameraModel
    from sim.core.io import atomic_path, write_json_atomic
    from sim.core.machine import cpu_description
    from sim.world.field_io import check_field_spec, resolve_field, resolve_field_ref
    from sim.world.world import World

    if not args.fields:
        p.error("give at least one FIELD")
    if args.out is None:
        p.error("--out is required")
    specs = [resolve_field_ref(f) for f in args.fields]
    try:
        for s in specs:
            check_field_spec(s)
        by_bands = {weights_bands(load_metadata(w)): w for w in args.weights}
    except (FileNotFoundError, ValueError) as exc:
        print(f"gsd-diagnosis: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    variants = {"off": [("base", False)], "on": [("gsd-calibrated", True)],
                "compare": [("base", False), ("gsd-calibrated", True)]}[args.gsd_calibration]
    # the per-GSD offsets were fitted single-pass, so a comparison with them is single-pass on both sides
    context_setting = "off" if args.gsd_calibration != "off" else args.context_pass
    camera = CameraModel()
    results: dict = {}
    meta: dict = {"gsds_cm": [g * 100 for g in args.gsds], "positions": args.positions, "seed": args.seed,
                  "min_labelled": args.min_labelled, "cpu": cpu_description(), "fields": {}}
    t_all = time.perf_counter()
    for spec, given in zip(specs, args.fields):
        t0 = time.perf_counter()
        field = resolve_field(spec)
        name = Path(given).name if not given.startswith("synthetic") else given
        try:
            weights = by_bands.get(tuple(field.bands)) or weights_for_bands(tuple(field.bands))
            segs = {v: GsdCalibratedSegmenter(Segmenter(weights, precision=args.precision, context_pass="off")) if on
                    else Segmenter(weights, precision=args.precision, context_pass=context_setting) for v, on in variants}
        except (FileNotFoundError, ValueError) as exc:
            print(f"gsd-diagnosis: {name}: {exc}", file=sys.stderr)
            return 2
        rng = np.random.default_rng(args.seed)
        poses = paired_poses(field, field.rect, camera, args.gsds, args.positions, rng, args.min_labelled)
        with World(field, renderer=args.renderer) as world:
            shots = render_paired(world, field, field.rect, camera, poses, args.gsds)
        results[name] = {}
        for v, seg in segs.items():
            preds = predict_paired(lambda imgs, g, s=seg: s.segment(imgs, gsd_m=g), shots)
            res = diagnose(name, shots, preds)
            per_position = res.pop("_per_position")
            results[name][v] = res
            if v == variants[0][0]:
                coarse_g, fine_g = max(args.gsds), min(args.gsds)
                rows = _examples(name, shots, preds, per_position[f"{coarse_g * 100:g}"], coarse_g, fine_g)
                safe = re.sub(r"[^A-Za-z0-9._-]+", "_", name)
                flip_figure(args.out / f"flips-{safe}.png", rows, tuple(field.bands))
        base = segs[variants[0][0]]
        context = base.context.describe() if isinstance(base, Segmenter) and base.context else "off"
        meta["fields"][name] = {"spec": spec, "weights": str(weights), "bands": list(field.bands), "context_pass": context,
                                "wall_s": round(time.perf_counter() - t0, 1)}
        print(f"gsd-diagnosis: {name} done in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        del field, shots
    meta["wall_s"] = round(time.perf_counter() - t_all, 1)
    write_json_atomic(args.out / "diagnosis.json", {"meta": meta, "results": results})
    md = f"Command: `python -m sim gsd-diagnosis {' '.join(argv if argv is not None else sys.argv[1:])}`; CPU {meta['cpu']}.\n\n"
    with atomic_path(args.out / "diagnosis.md") as tmp:
        tmp.write_text(md + format_markdown(results) + "\n" + format_comparison(results) + "\n")
    print(format_markdown(results) + "\n" + format_comparison(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
