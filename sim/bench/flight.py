"""The flight loop alone: a 100-waypoint lawnmower flown by the controller on the rotor-force vehicle."""
from __future__ import annotations

import time

from planner.coverage import lawnmower_over_rect
from sim.core.camera import CameraModel
from sim.core.geometry import Rect
from sim.flight.simulator import FlightSim


def bench_flight(columns: int = 10, rows: int = 10, altitude_m: float = 10.0) -> dict:
    """Fly the planner's lawnmower of columns x rows footprints at altitude_m and time it.

    Returns physics_steps_per_s (wall), flight_rtf (simulated s per wall s),
    physics_steps_per_cpu_s (per second of this process's CPU time), the step count,
    simulated and wall seconds, tracking statistics and the flown-vs-Ruckig margins.
    """
    camera = CameraModel()
    fw, fh = camera.footprint(altitude_m)
    plan = lawnmower_over_rect(camera, Rect(0.0, 0.0, columns * fw, rows * fh), altitude_m)
    sim = FlightSim(home=(plan[0].x, plan[0].y))
    try:
        t_wall, t_cpu = time.perf_counter(), time.process_time()
        results = [sim.fly_to(wp) for wp in plan]
        wall = time.perf_counter() - t_wall
        cpu = time.process_time() - t_cpu
        stats = sim.telemetry.tracking_stats("flight")
        margins = [r.flown_s - r.ruckig_duration_s for r in results]
        return {
            "waypoints": len(plan),
            "physics_steps": sim.physics_steps,
            "sim_s": sim.time_s,
            "wall_s": wall,
            "physics_steps_per_s": sim.physics_steps / wall,
            "flight_rtf": sim.time_s / wall,
            # CPU time of this process: what the loop costs when other work shares the cores.
            "physics_steps_per_cpu_s": sim.physics_steps / cpu if cpu > 0 else float("nan"),
            "tracking_median_m": stats["median_m"],
            "tracking_p95_m": stats["p95_m"],
            "tracking_max_m": sim.max_tracking_error_m,
            "settle_margin_mean_s": sum(margins) / len(margins),
            "settle_margin_max_s": max(margins),
            "ruckig_total_s": sum(r.ruckig_duration_s for r in results),
            "analytic_total_s": sum(r.analytic_s for r in results),
            "max_capture_speed_mps": max(r.capture_speed_mps for r in results),
        }
    finally:
        sim.close()
