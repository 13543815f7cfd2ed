"""What a plan costs in mission time, priced before it is flown.

The planner does not fly; the conductor injects `leg_s(a, b)`, the duration of one rest-to-rest
leg between two points (the flight's own Ruckig trajectory with the flight's limits), so the
prices here use the same kinematics as the flight. Each extra image also costs the compute
hover (segmentation and decision) at that stop.
"""
from __future__ import annotations

from typing import Callable, Sequence

from planner.coverage import descent_plan
from sim.core.camera import CameraModel
from sim.core.pose import Pose

Point = tuple[float, float, float]
LegDuration = Callable[[Point, Point], float]
"""Seconds of a rest-to-rest leg from one point to another (world metres)."""


def path_time_s(poses: Sequence[Pose], leg_s: LegDuration) -> float:
    """Sum of the leg durations along consecutive poses."""
    points = [p.position for p in poses]
    return sum(leg_s(a, b) for a, b in zip(points, points[1:]))


def descent_time_s(camera: CameraModel, leg_s: LegDuration, h_max: float, h_prime: float,
                   per_image_compute_s: float) -> float:
    """Extra mission time of one descent at h_prime over an interior h_max region.

    Legs of w_i -> sub-plan -> w_{i+1} minus the direct leg w_i -> w_{i+1}, plus the compute
    hover at each extra image.
    """
    fw, _ = camera.footprint(h_max)
    parent, nxt = Pose(0.0, 0.0, h_max), Pose(fw, 0.0, h_max)
    sub = descent_plan(camera, parent, h_prime, nxt)
    via = path_time_s([parent, *sub, nxt], leg_s)
    return via - path_time_s([parent, nxt], leg_s) + len(sub) * per_image_compute_s


def plan_time_s(plan: Sequence[Pose], leg_s: LegDuration, per_image_compute_s: float) -> float:
    """Mission time of a plan from its first waypoint: its legs plus the compute hover at every stop."""
    return path_time_s(plan, leg_s) + len(plan) * per_image_compute_s
