"""The route: descents inserted after the stop they look closer at, their bookkeeping, and the
time model that prices them (planner.timing) on the flight's own legs."""
from __future__ import annotations

import math

import pytest

from planner.coverage import descent_plan, field_lawnmower, footprint_rect
from planner.route import COVERAGE, DESCENT, Route
from planner.timing import descent_time_s, path_time_s, plan_time_s
from sim.core.camera import CameraModel
from sim.core.geometry import Rect
from sim.flight.trajectory import Leg, TrajectoryLimits

CAM = CameraModel()
H_MAX = CAM.altitude_for_gsd(0.03)


def leg_s(a, b):
    return Leg(a, b, 0.0, 0.0, TrajectoryLimits()).duration_s


def _length(pts):
    return sum(math.dist(a.position, b.position) for a, b in zip(pts, pts[1:]))


def test_route_without_descents_is_the_coverage_plan():
    plan = field_lawnmower(CAM, 40.0, 30.0, H_MAX)
    route = Route(plan, CAM)
    stops = list(route)
    assert [s.pose for s in stops] == plan and all(s.kind == COVERAGE for s in stops)
    assert [s.index for s in stops] == list(range(len(plan))) and route.done == len(plan)


def test_descent_is_inserted_before_the_next_coverage_stop():
    plan = field_lawnmower(CAM, 40.0, 30.0, H_MAX)
    h = CAM.altitude_for_gsd(0.015)
    route = Route(plan, CAM)
    it = iter(route)
    next(it)
    second = next(it)
    descent = route.descend(second, h, parent_image=1, sigma_hmax=0.2)
    poses = route.poses
    assert poses[:2] == plan[:2] and poses[2 + descent.stops:] == plan[2:]
    sub = poses[2:2 + descent.stops]
    assert all(p.z == pytest.approx(h) for p in sub)
    assert descent.region == footprint_rect(CAM, plan[1])
    # the chosen start corner is no longer than the north-west default
    nw = descent_plan(CAM, plan[1], h)
    assert _length([plan[1], *sub, plan[2]]) <= _length([plan[1], *nw, plan[2]]) + 1e-9
    kinds = [s.kind for s in it]
    assert kinds[:descent.stops] == [DESCENT] * descent.stops and set(kinds[descent.stops:]) == {COVERAGE}


def test_descent_bookkeeping_completes_on_its_last_stop():
    plan = field_lawnmower(CAM, 40.0, 30.0, H_MAX)
    route = Route(plan, CAM, within=Rect(0.0, 0.0, 40.0, 30.0))
    first = next(iter(route))
    descent = route.descend(first, CAM.altitude_for_gsd(0.015), parent_image=0, sigma_hmax=0.3)
    with pytest.raises(ValueError, match="not complete"):
        route.descend(first, CAM.altitude_for_gsd(0.015), 0, 0.3)
    finished = None
    for i, stop in enumerate(route):
        if stop.kind != DESCENT:
            break
        finished = route.observe(stop, f"obs{i}")
        assert (finished is None) == (i < descent.stops - 1)
    assert finished is descent and finished.observations == [f"obs{i}" for i in range(descent.stops)]
    assert route.pending is None


def test_only_the_stop_just_reached_can_be_descended_from():
    plan = field_lawnmower(CAM, 40.0, 30.0, H_MAX)
    route = Route(plan, CAM)
    it = iter(route)
    first, _ = next(it), next(it)
    with pytest.raises(ValueError, match="just reached"):
        route.descend(first, CAM.altitude_for_gsd(0.015), 0, 0.2)
    with pytest.raises(ValueError, match="not a stop of a descent"):
        route.observe(first, None)


def test_descent_time_is_positive_and_largest_for_the_finest_level():
    # not monotone in between: 2.5 and 2.0 cm/px both take 2 x 2 images, and the 2.0 grid is tighter
    times = [descent_time_s(CAM, leg_s, H_MAX, CAM.altitude_for_gsd(g), 0.1) for g in (0.025, 0.02, 0.015, 0.01)]
    assert all(t > 0 for t in times)
    assert times[-1] == max(times)  # 1.0 cm/px: 3 x 3 images
    assert times[-1] > 1.5 * min(times)


def test_lawnmower_time_is_its_legs_plus_compute():
    plan = field_lawnmower(CAM, 40.0, 30.0, H_MAX)
    assert plan_time_s(plan, leg_s, 0.5) == pytest.approx(path_time_s(plan, leg_s) + 0.5 * len(plan))


def test_descent_stops_carry_their_descent():
    plan = field_lawnmower(CAM, 40.0, 30.0, H_MAX)
    route = Route(plan, CAM)
    first = next(iter(route))
    assert first.descent is None and route.pending_descents == []
    descent = route.descend(first, CAM.altitude_for_gsd(0.02), parent_image=0, sigma_hmax=0.3)
    assert route.pending_descents == [descent] and not route.chain
    for stop in route:
        if stop.kind == COVERAGE:
            assert stop.descent is None
            break
        assert stop.descent is descent
        route.observe(stop, None)
    assert route.pending_descents == [] and descent.complete
