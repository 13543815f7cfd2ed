"""`python -m sim.experiments`: the paper's comparison on one field, every strategy flown.

Runs the lawnmower at every GSD level, then non-adaptive, linear and adaptive (all starting at
the highest level), each a full `python -m sim.run` mission in this process, and prints a
Markdown table (mIoU, crop/weed mIoU, mission time and its split, images) with, as last line,
one JSON object.  Each mission's outputs go to OUT/<strategy>[-gsd]/.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from planner.altitudes import DEFAULT_GSD_LEVELS_CM, parse_gsd_levels
from sim.mission.config import DEFAULT_INIT_FIELD_SPEC


def _runs(levels: tuple[float, ...], price_scales: list[float]) -> list[tuple[str, list[str]]]:
    runs = [(f"lawnmower-{g:g}", ["--strategy", "lawnmower", "--gsd", f"{g:g}"]) for g in sorted(levels)]
    for scale in price_scales:
        suffix = "" if scale == 1.0 else f"-price{scale:g}"
        runs += [(s + suffix, ["--strategy", s, "--price-scale", f"{scale:g}"]) for s in ("non-adaptive", "linear", "adaptive")]
    return runs


def markdown_table(rows: list[dict]) -> str:
    region = any(r.get("region_miou") is not None for r in rows)
    head = "| strategy | field mIoU | crop/weed mIoU |" + (" region mIoU |" if region else "")
    lines = [head + " mission time (s) | flight / segm. / planning (s) | trapezoid formula (s) | images | descents |",
             "| --- " * (8 + region) + "|"]
    for r in rows:
        t = r["time_s"]
        reg = f" {r['region_miou']:.3f} |" if region else ""
        lines.append(f"| {r['name']} | {r['miou']:.3f} | {r['miou_interest']:.3f} |{reg} {t['total']:.0f} | "
                     f"{t['flight']:.0f} / {t['segmentation']:.1f} / {t['planning']:.1f} | "
                     f"{r['analytic_flight_time_s']:.0f} | {r['images']} | {r['descents']} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.experiments", description=__doc__.splitlines()[0])
    ap.add_argument("--field", default=None, help="mission field (default: the embedded default)")
    ap.add_argument("--init-field", default=DEFAULT_INIT_FIELD_SPEC)
    ap.add_argument("--gsd-levels", default=",".join(f"{g:g}" for g in DEFAULT_GSD_LEVELS_CM))
    ap.add_argument("--compute-time", default="measured")
    ap.add_argument("--renderer", default="auto", choices=("auto", "egl", "tiny"))
    ap.add_argument("--eval-region", default=None, help="X0,Y0,X1,Y1 (metres): also score this part of the field")
    ap.add_argument("--price-scales", default="1", help="comma-separated --price-scale values for the adaptive strategies")
    ap.add_argument("--only", default="", help="comma-separated run names to fly (default: all)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    try:
        levels = parse_gsd_levels(args.gsd_levels)
    except ValueError as exc:
        ap.error(f"--gsd-levels: {exc}")
    try:
        price_scales = [float(v) for v in args.price_scales.split(",")]
    except ValueError:
        ap.error(f"--price-scales: expected numbers separated by commas, got {args.price_scales!r}")
    from sim.run import main as run_main

    common = ["--init-field", args.init_field, "--gsd-levels", args.gsd_levels, "--compute-time", args.compute_time,
              "--renderer", args.renderer, "--no-progress"]
    if args.field:
        common += ["--field", args.field]
    if args.eval_region:
        common += ["--eval-region", args.eval_region]
    only = {s.strip() for s in args.only.split(",") if s.strip()}
    rows = []
    for name, extra in _runs(levels, price_scales):
        if only and name not in only:
            continue
        out = args.out / name
        print(f"== {name}", file=sys.stderr)
        rc = run_main(extra + common + ["--out", str(out)])
        if rc != 0:
            print(f"error: run {name} failed with exit code {rc}", file=sys.stderr)
            return rc
        res = json.loads((out / "results.json").read_text())
        rows.append({"name": name, "miou": res["miou"], "miou_interest": res["miou_interest"], "time_s": res["time_s"],
                     "images": res["images"], "descents": len(res["descents"]), "field": res["field"],
                     "analytic_flight_time_s": res["analytic_flight_time_s"], "wall_s": res["wall_s"],
                     "region_miou": (res.get("eval_region") or {}).get("miou")})
    print(markdown_table(rows))
    print(json.dumps({"field": rows[0]["field"] if rows else None, "runs": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
