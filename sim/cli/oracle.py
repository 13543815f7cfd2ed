"""`python -m sim oracle FIELD`: the oracle's adaptive curve beside the lawnmower curve
(sim.experiments.oracle). Prints one line per step; the last line is one JSON object (the best
margin and where it is reached)."""
from __future__ import annotations

import argparse
import json
import sys

from sim.cli.run import add_mission_arguments, mission_overrides
from sim.mission.config import MissionConfig

ORACLE_SETTINGS = ("gsd_levels_cm", "vehicle", "camera", "objective", "weights", "renderer", "compute_time_s", "cache_dir")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim oracle", description=__doc__.splitlines()[0])
    ap.add_argument("field", help="a labelled field: a folder, a reference field's name (weedmap-a) or synthetic:SEED[:WxH]")
    add_mission_arguments(ap, only=ORACLE_SETTINGS)
    ap.add_argument("--steps", type=int, default=12, help="descents to print (default 12)")
    args = ap.parse_args(argv)
    from sim.experiments.oracle import oracle_report
    from sim.world.field_io import resolve_field_ref

    try:
        # the positional FIELD is also a MissionConfig setting's name, so mission_overrides picks it up as given
        overrides = {"compute_time_s": 0.1, **mission_overrides(args), "field": resolve_field_ref(args.field)}
        report = oracle_report(MissionConfig(**overrides))
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{report.field}: {report.regions} h_max regions, levels {report.gsd_levels_cm} cm/px, vehicle {report.vehicle}")
    print("lawnmower curve (region tiles): " + ", ".join(f"{p.gsd:g} cm/px {p.time_s:.0f} s {p.score:.3f}"
                                                         for p in report.curve))
    print("descent times: " + ", ".join(f"{g:g} cm/px {t:.1f} s" for g, t in zip(report.gsd_levels_cm, report.descent_times_s)))
    for n, step in enumerate(report.steps[1:args.steps + 1], 1):
        print(f"  {n:2d} descents: +region {step.region} at {report.gsd_levels_cm[step.level]:g} cm/px  "
              f"t {step.time_s:6.1f} s  {report.objective} {step.score:.3f}  margin {report.margin(step):+.4f}")
    margin, at = report.best(args.steps)
    print(json.dumps({"field": report.field, "gsd_levels_cm": list(report.gsd_levels_cm), "vehicle": report.vehicle,
                      "objective": report.objective,
                      "best_margin": round(margin, 4), "at_time_s": round(at.time_s, 1),
                      "descents_available": len(report.steps) - 1}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
