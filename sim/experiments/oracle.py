"""`python -m sim.experiments.oracle FIELD`: the oracle's adaptive curve beside the lawnmower curve.

How much an adaptive mission could win on a labelled field at all, before any rule is blamed: the
field's h_max regions are observed at every level as in the offline initialisation (on the field
itself; cached), each descent is priced by planner.timing with the vehicle's own Ruckig limits,
and planner.oracle takes the descents greedily by their true gain per second. The lawnmower curve
here is scored the same way (every region at one level), so the two are comparable; flown
lawnmowers differ from it by the coverage plan's overlap (a few 0.01 mIoU). Prints one line per
step; the last line is one JSON object (the best margin and where it is reached).
"""
from __future__ import annotations

import argparse
import json
import sys


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.experiments.oracle", description=__doc__.splitlines()[0])
    ap.add_argument("field", help="a labelled field: a folder, a reference field's name (weedmap-a) or synthetic:SEED[:WxH]")
    ap.add_argument("--gsd-levels", default=None, help="GSD levels in cm/px, comma separated (default 1.0,1.5,2.0,2.5,3.0)")
    ap.add_argument("--vehicle", default="quadrotor", help="vehicle profile (default quadrotor)")
    ap.add_argument("--steps", type=int, default=12, help="descents to print (default 12)")
    args = ap.parse_args(argv)

    from perception.inference import Segmenter
    from perception.weights import weights_for_bands
    from planner.altitudes import altitude_levels, parse_gsd_levels
    from planner.oracle import oracle_curve
    from planner.timing import descent_time_s
    from sim.experiments.summary import Point, curve_at
    from sim.mission.config import NOMINAL_COMPUTE_S, MissionConfig
    from sim.mission.offline_init import initialisation_data, lawnmower_time_s, leg_duration
    from sim.world.field_io import resolve_field, resolve_field_ref

    try:
        try:
            levels_cm = parse_gsd_levels(args.gsd_levels) if args.gsd_levels else None
        except ValueError as exc:
            raise ValueError(f"--gsd-levels: {exc}") from None
        spec = resolve_field_ref(args.field)
        config = MissionConfig(field=spec, vehicle=args.vehicle,
                               **({"gsd_levels_cm": levels_cm} if levels_cm else {}))
        field = resolve_field(spec)
        levels = altitude_levels(config.camera, config.gsd_levels_cm)
        data, _ = initialisation_data(field, levels, Segmenter(weights_for_bands(field.bands)))
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    leg = leg_duration(config.limits)
    lm_times = [lawnmower_time_s(config.camera, field, h, leg, NOMINAL_COMPUTE_S) for h in levels.altitudes_m]
    lm_gains = data.lawnmower_gains()
    descents = [descent_time_s(config.camera, leg, levels.h_max, h, NOMINAL_COMPUTE_S) for h in levels.altitudes_m[:-1]]
    steps = oracle_curve(data, descents, lm_times[-1])
    base = steps[0].miou
    curve = sorted((Point(f"lawnmower-{g:g}", g, base + lm_gains[k], 0.0, lm_times[k], 0.0, 0, 0, 1)
                    for k, g in enumerate(levels.gsd_cm)), key=lambda p: p.time_s)
    print(f"{field.name}: {len(data.regions)} h_max regions, levels {levels.gsd_cm} cm/px, vehicle {args.vehicle}")
    print("lawnmower curve (region tiles): " + ", ".join(f"{p.gsd:g} cm/px {p.time_s:.0f} s {p.miou:.3f}" for p in curve))
    print("descent times: " + ", ".join(f"{g:g} cm/px {t:.1f} s" for g, t in zip(levels.gsd_cm, descents)))
    best = (0.0, steps[0])
    for n, step in enumerate(steps[1:args.steps + 1], 1):
        m = step.miou - curve_at(curve, step.time_s)
        best = max(best, (m, step), key=lambda b: b[0])
        print(f"  {n:2d} descents: +region {step.region} at {levels.gsd_cm[step.level]:g} cm/px  "
              f"t {step.time_s:6.1f} s  mIoU {step.miou:.3f}  lawnmower curve {curve_at(curve, step.time_s):.3f}  "
              f"margin {m:+.4f}")
    print(json.dumps({"field": field.name, "levels_cm": list(levels.gsd_cm), "vehicle": args.vehicle,
                      "best_margin": round(best[0], 4), "at_time_s": round(best[1].time_s, 1),
                      "descents_available": len(steps) - 1}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
