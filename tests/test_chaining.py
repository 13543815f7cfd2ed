"""Chained descents (Route(chain=True)): a row's chosen regions flown in one low pass after the
row, their bookkeeping and the row order after it; and the chain prices of planner.timing
against what the flight flies (sim.flight, physics)."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from planner.coverage import descent_candidates, descent_plan, field_lawnmower, footprint_rect
from planner.route import COVERAGE, DESCENT, Route, coverage_rows, low_pass_plan
from planner.timing import (
    chain_price_s,
    chained_descent_time_s,
    descent_time_s,
    low_pass_time_s,
    opening_descent_time_s,
    path_time_s,
    transit_time_s,
)
from sim.core.camera import CameraModel
from sim.core.datamask import DataMask
from sim.core.geometry import Rect
from sim.core.pose import Pose
from sim.flight.simulator import FlightSim
from sim.flight.trajectory import Leg, TrajectoryLimits

CAM = CameraModel()
H_MAX = CAM.altitude_for_gsd(0.03)  # 16.5 m, footprint 14.4 m x 10.8 m
FW, FH = CAM.footprint(H_MAX)
H1, H2 = CAM.altitude_for_gsd(0.01), CAM.altitude_for_gsd(0.02)  # 5.5 m (3 x 3 images), 11 m (2 x 2)
COMPUTE_S = 0.1


def leg_s(a, b):
    return Leg(a, b, 0.0, 0.0, TrajectoryLimits()).duration_s


def grid_field(cols: int, rows: int) -> tuple[list[Pose], Rect]:
    """Coverage of a field of exactly cols x rows footprints (no overhang: every region interior)."""
    rect = Rect(0.0, 0.0, cols * FW, rows * FH)
    return field_lawnmower(CAM, rect.width, rect.height, H_MAX), rect


def walk(route: Route, choose=lambda stop, n: None) -> list:
    """Walk the route as the conductor does: decide at coverage stops (choose -> altitude or None),
    observe descent stops. Returns the stops and the descents in the order they completed."""
    stops, finished, n = [], [], 0
    for stop in route:
        stops.append(stop)
        if stop.kind == COVERAGE:
            altitude = choose(stop, n)
            n += 1
            if altitude is not None:
                route.descend(stop, altitude, parent_image=len(stops) - 1, sigma_hmax=0.1)
        else:
            done = route.observe(stop, ("obs", stop.index))
            if done is not None:
                finished.append(done)
    return stops, finished


def by_number(pattern: dict[int, float]):
    """choose() from {coverage stop number in the order flown: altitude}."""
    return lambda stop, n: pattern.get(n)


# ---------------------------------------------------------------------------------------- route
def test_chain_route_without_descents_is_the_coverage_plan():
    plan, rect = grid_field(4, 3)
    route = Route(plan, CAM, within=rect, chain=True)
    stops, finished = walk(route)
    assert [s.pose for s in stops] == plan and all(s.kind == COVERAGE for s in stops)
    assert finished == [] and not route.reversed_rows
    assert coverage_rows(plan) == [0] * 4 + [1] * 4 + [2] * 4


def test_low_pass_follows_the_row_in_reverse_order_without_climbing():
    plan, rect = grid_field(4, 2)
    route = Route(plan, CAM, within=rect, chain=True)
    it = iter(route)
    chosen = []
    for n in range(4):  # the first row; choose stops 0, 1 and 2 (not the last)
        stop = next(it)
        assert stop.kind == COVERAGE and stop.pose == plan[n]
        if n < 3:
            chosen.append(route.descend(stop, H1, n, 0.2))
    assert all(d.stops == 0 and not d.complete for d in chosen)  # not planned before the row ends
    assert len(route) == len(plan)  # nothing inserted yet
    low = []
    while True:
        stop = next(it)
        if stop.kind == COVERAGE:
            break
        low.append(stop)
    # reverse row order: the region of stop 2, then 1, then 0; each descent's stops consecutive
    order = [d for d, _ in itertools.groupby(s.descent for s in low)]
    assert order == chosen[::-1]
    assert [d.stops for d in chosen] == [9, 9, 9] and len(low) == 27
    assert all(s.kind == DESCENT and s.pose.z == pytest.approx(H1) for s in low)  # no h_max stop in between
    for d in chosen:
        region = d.region
        mine = [s.pose for s in low if s.descent is d]
        assert all(region.contains_point(p.x, p.y) for p in mine)
        assert region == footprint_rect(CAM, plan[chosen.index(d)])
    # the legs between sub-plans are short: from one region into its neighbour
    for a, b in zip(low, low[1:]):
        if a.descent is not b.descent:
            assert math.dist(a.pose.position, b.pose.position) < FW
    # the low pass ended over the first region (west): the next row is flown from the west
    assert route.reversed_rows and stop.pose == plan[-1]


def test_low_pass_corners_give_the_shortest_path():
    """The corners of all sub-plans together: no other combination of descent_candidates is shorter,
    and one region flown from its own stop is descent_plan's choice."""
    plan, rect = grid_field(4, 2)
    start, nxt = plan[3], plan[4]
    regions = [(plan[3], H2), (plan[2], H2), (plan[0], H1)]
    subs, length = low_pass_plan(CAM, start, regions, nxt, within=rect)
    flat = [start, *[w for s in subs for w in s], nxt]
    assert length == pytest.approx(sum(math.dist(a.position, b.position) for a, b in zip(flat, flat[1:])))
    options = [[sub for _, sub in descent_candidates(CAM, p, h, rect)] for p, h in regions]
    for combo in itertools.product(*options):
        other = [start, *[w for s in combo for w in s], nxt]
        assert length <= sum(math.dist(a.position, b.position) for a, b in zip(other, other[1:])) + 1e-9
    one, _ = low_pass_plan(CAM, plan[1], [(plan[1], H1)], plan[2])
    assert one == [descent_plan(CAM, plan[1], H1, plan[2])]


def test_sub_plans_at_different_altitudes_are_joined_by_one_direct_leg():
    plan, rect = grid_field(3, 2)
    route = Route(plan, CAM, within=rect, chain=True)
    stops, finished = walk(route, by_number({0: H1, 1: H2}))
    kinds = [s.kind for s in stops]
    first = kinds.index(DESCENT)
    low = stops[first:first + 4 + 9]
    assert stops[first - 1].pose == plan[2]  # after the row's last stop
    assert [s.pose.z for s in low] == pytest.approx([H2] * 4 + [H1] * 9)  # 11 m region first, then straight down to 5.5 m
    assert all(s.kind == DESCENT for s in low) and stops[first + 13].kind == COVERAGE
    assert [d.altitude_m for d in finished] == pytest.approx([H2, H1])


def test_several_descents_pending_at_once():
    plan, rect = grid_field(3, 2)
    route = Route(plan, CAM, within=rect, chain=True)
    it = iter(route)
    descents = []
    for n in range(3):
        stop = next(it)
        descents.append(route.descend(stop, H2 if n != 1 else H1, n, 0.1 * n))
    with pytest.raises(ValueError, match="already chosen"):
        route.descend(stop, H1, 2, 0.2)
    assert route.pending_descents == descents and route.pending is None
    seen = {id(d): [] for d in descents}
    completed = []
    for stop in it:
        if stop.kind == COVERAGE:
            with pytest.raises(ValueError, match="not a stop of a descent"):
                route.observe(stop, None)
            break
        seen[id(stop.descent)].append(stop.index)
        done = route.observe(stop, stop.index)
        if done is not None:
            completed.append(done)
            assert done is stop.descent and done.complete and done.observations == seen[id(done)]
            assert all(d is not done for d in route.pending_descents)
    assert completed == descents[::-1] and route.pending_descents == []
    assert [d.stops for d in descents] == [4, 9, 4]
    assert [d.sigma_hmax for d in descents] == [0.0, 0.1, 0.2] and [d.parent_image for d in descents] == [0, 1, 2]


def test_only_the_stop_just_reached_can_be_chosen_and_bad_altitudes_fail_at_once():
    plan, rect = grid_field(3, 2)
    route = Route(plan, CAM, within=rect, chain=True)
    it = iter(route)
    first, second = next(it), next(it)
    with pytest.raises(ValueError, match="just reached"):
        route.descend(first, H1, 0, 0.2)
    with pytest.raises(ValueError, match="below the parent"):
        route.descend(second, H_MAX + 1.0, 1, 0.2)
    assert route.pending_descents == []


@pytest.mark.parametrize("pattern", [{0: H1}, {1: H2}, {0: H1, 2: H1}, {3: H2, 4: H2, 7: H1}, {8: H1}, {}])
def test_every_coverage_stop_is_visited_once_in_a_boustrophedon(pattern):
    plan, rect = grid_field(3, 3)
    route = Route(plan, CAM, within=rect, chain=True)
    stops, finished = walk(route, by_number(pattern))
    cover = [s.pose for s in stops if s.kind == COVERAGE]
    assert sorted(cover, key=lambda p: (-p.y, p.x)) == sorted(plan, key=lambda p: (-p.y, p.x))
    assert len(set(cover)) == len(plan)
    # rows in order north to south, each flown whole; coverage stops flown one after the other are
    # neighbours (the boustrophedon), also from one row to the next where no low pass lies between
    assert [round(p.y, 6) for p in cover] == [round(p.y, 6) for p in plan]
    for a, b in zip(stops, stops[1:]):
        if a.kind == b.kind == COVERAGE:
            step = (abs(a.pose.x - b.pose.x), abs(a.pose.y - b.pose.y))
            assert step in [pytest.approx((FW, 0.0)), pytest.approx((0.0, FH))]
    assert len(finished) == len(pattern)
    assert all(d.complete and d.observations for d in finished)
    assert len(stops) == len(plan) + sum(d.stops for d in finished)


def test_the_next_row_is_reversed_when_the_low_pass_ends_at_its_far_end():
    plan, rect = grid_field(3, 3)
    # the first stop of row 0 (west): the low pass ends in the west, row 1 is flown west to east
    route = Route(plan, CAM, within=rect, chain=True)
    stops, _ = walk(route, by_number({0: H1}))
    cover = [s.pose for s in stops if s.kind == COVERAGE]
    assert cover[3:6] == plan[3:6][::-1] and cover[6:] == plan[6:][::-1] and route.reversed_rows
    low = [s for s in stops if s.kind == DESCENT]
    assert math.dist(low[-1].pose.position, cover[3].position) < math.dist(low[-1].pose.position, plan[3].position)
    # the last stop of row 0 (east): row 1 keeps its order
    route = Route(plan, CAM, within=rect, chain=True)
    stops, _ = walk(route, by_number({2: H1}))
    assert [s.pose for s in stops if s.kind == COVERAGE] == plan and not route.reversed_rows
    # reversed twice: row 0 ends west after its low pass, row 1 (now west to east) ends west again
    route = Route(plan, CAM, within=rect, chain=True)
    stops, _ = walk(route, by_number({0: H1, 3: H2}))
    assert [s.pose for s in stops if s.kind == COVERAGE] == plan[:3] + plan[3:6][::-1] + plan[6:]
    assert not route.reversed_rows


def test_the_last_row_gets_its_low_pass_at_the_end_of_the_route():
    plan, rect = grid_field(3, 2)
    route = Route(plan, CAM, within=rect, chain=True)
    stops, finished = walk(route, by_number({4: H2}))  # the middle stop of the last row
    assert [s.kind for s in stops] == [COVERAGE] * 6 + [DESCENT] * 4
    assert len(finished) == 1 and finished[0].region == footprint_rect(CAM, plan[4])


def test_chain_context_is_the_previous_stop_of_the_same_row():
    plan, rect = grid_field(3, 2)
    route = Route(plan, CAM, within=rect, chain=True)
    context = []
    pattern = {0: H1, 1: H2, 2: H2}  # row 1 (stops 3..5): nothing chosen, and 3 follows a chosen row end

    def choose(stop, n):
        context.append(route.chain_context(stop))
        return pattern.get(n)

    stops, _ = walk(route, choose)
    assert context == [None, H1, H2, None, None, None]
    assert all(route.chain_context(s) is None for s in stops if s.kind == DESCENT)
    plain = Route(plan, CAM, within=rect)  # not chain mode
    stops, _ = walk(plain, lambda stop, n: H1 if n == 0 else None)
    assert stops[0].kind == COVERAGE and stops[10].kind == COVERAGE and stops[9].kind == DESCENT
    assert plain.chain_context(stops[10]) is None


def test_chain_context_follows_the_order_flown_in_a_reversed_row():
    plan, rect = grid_field(3, 3)
    route = Route(plan, CAM, within=rect, chain=True)
    seen = []

    def choose(stop, n):
        seen.append((stop.pose, route.chain_context(stop)))
        return {0: H1, 3: H2, 4: H2}.get(n)

    walk(route, choose)
    assert route.reversed_rows is False  # reversed after row 0, again after row 1
    row1 = seen[3:6]
    assert [p for p, _ in row1] == plan[3:6][::-1]  # row 1 flown west to east
    assert [c for _, c in row1] == [None, H2, H2]


def test_low_pass_stays_in_the_field_and_skips_no_data():
    # a 40 m x 30 m field: 3 x 3 stops whose outer footprints overhang; data only west of x = 30 m
    cells = np.zeros((60, 80), bool)
    cells[:, :60] = True
    data = DataMask(cells, 0.5, 40.0, 30.0)
    rect = Rect(0.0, 0.0, 40.0, 30.0)
    plan = field_lawnmower(CAM, 40.0, 30.0, H_MAX)
    route = Route(plan, CAM, within=rect, data=data, chain=True)
    stops, finished = walk(route, by_number({1: H1, 2: H1}))
    low = [s for s in stops if s.kind == DESCENT]
    assert low and all(s.kind == DESCENT for s in low)
    for s in low:
        fp = footprint_rect(CAM, s.pose)
        assert fp.intersection(rect) is not None and data.any(fp)
    # the east region (reaching to 41.6 m, data to 30 m) has fewer stops than the middle one
    east, middle = finished
    assert east.region == footprint_rect(CAM, plan[2]) and 0 < east.stops < middle.stops == 9
    assert all(s.pose.x < 30.0 + 0.5 * CAM.footprint(H1)[0] for s in low)


# ---------------------------------------------------------------------------------------- prices
def test_chain_prices_are_positive_and_the_chain_is_linear():
    for h in (H1, H2):
        opening = opening_descent_time_s(CAM, leg_s, H_MAX, h, COMPUTE_S)
        chained = chained_descent_time_s(CAM, leg_s, H_MAX, h, COMPUTE_S)
        assert opening > 0 and chained > 0
        for k in range(1, 6):  # a whole row of k chosen regions
            flown = low_pass_time_s(CAM, leg_s, H_MAX, k, {i: h for i in range(k)}, COMPUTE_S)
            assert opening + (k - 1) * chained == pytest.approx(flown, rel=0.03)
    # 1.0 cm/px: chaining saves the vertical legs (the sub-plan is the bulk of a descent)
    assert chained_descent_time_s(CAM, leg_s, H_MAX, H1, COMPUTE_S) < opening_descent_time_s(CAM, leg_s, H_MAX, H1, COMPUTE_S)
    assert opening_descent_time_s(CAM, leg_s, H_MAX, H1, 0.5) - opening_descent_time_s(CAM, leg_s, H_MAX, H1, 0.0) == pytest.approx(9 * 0.5)


def test_transits():
    for h in (H1, H2):
        for kind in ("approach", "gap", "return"):
            assert transit_time_s(CAM, leg_s, H_MAX, h, 0, kind) == 0.0
            t = [transit_time_s(CAM, leg_s, H_MAX, h, d, kind) for d in (1, 2, 3)]
            assert t[0] < t[1] < t[2] and t[2] > 0
        # a gap is flown at h' at the horizontal speed: one footprint width at 4 m/s per stop more
        gaps = [transit_time_s(CAM, leg_s, H_MAX, h, d, "gap") for d in (1, 2, 3)]
        assert np.diff(gaps) == pytest.approx([FW / 4.0] * 2, rel=0.02)
    with pytest.raises(ValueError, match="kind"):
        transit_time_s(CAM, leg_s, H_MAX, H1, 1, "detour")


def test_chain_price_matches_the_routes_own_low_pass():
    """The per-region model against the route's low pass priced leg by leg: every pattern of rows
    of 3 - 5 stops (bounds measured: see planner.timing.chain_price_s)."""
    for h, bound in ((H1, 0.052), (H2, 0.048)):
        for n in (3, 4, 5):
            for k in range(1, n + 1):
                for cols in itertools.combinations(range(n), k):
                    exact = low_pass_time_s(CAM, leg_s, H_MAX, n, {i: h for i in cols}, COMPUTE_S)
                    model = chain_price_s(CAM, leg_s, H_MAX, h, n, cols, COMPUTE_S)
                    assert model == pytest.approx(exact, rel=bound), (h, n, cols)
                    if cols[-1] == n - 1 and min(cols[0], n - 1 - cols[0]) == 0:
                        assert model == pytest.approx(exact, rel=0.03), (h, n, cols)


# ---------------------------------------------------------------------------------------- flown
def fly(poses: list[Pose]) -> float:
    """Mission time of flying `poses` from take-off, with the fixed compute hover at every stop."""
    sim = FlightSim(home=(poses[0].x, poses[0].y))
    try:
        for pose in poses:
            sim.fly_to(pose)
            sim.hover(COMPUTE_S, "segmentation")
        return sim.time_s
    finally:
        sim.close()


@pytest.fixture(scope="module")
def plain_flown():
    cache: dict[int, float] = {}

    def get(cols: int) -> float:
        if cols not in cache:
            cache[cols] = fly(grid_field(cols, 2)[0])
        return cache[cols]

    return get


# (row length, positions chosen in the first row, altitude): one region, two adjacent, two with a
# gap, a whole row, a region away from the row's end
FLOWN = [
    (3, (2,), H1), (3, (1, 2), H1), (3, (0, 2), H1), (3, (0, 1, 2), H1), (5, (0,), H1),
    (3, (2,), H2), (4, (2, 3), H2), (3, (0, 2), H2), (4, (0, 1, 2, 3), H2), (4, (0, 3), H2),
]


@pytest.mark.parametrize("cols, chosen, h", FLOWN)
def test_chain_prices_match_the_flown_mission(plain_flown, cols, chosen, h):
    plan, rect = grid_field(cols, 2)
    route = Route(plan, CAM, within=rect, chain=True)
    stops, finished = walk(route, by_number({i: h for i in chosen}))
    assert len(finished) == len(chosen)
    flown = fly([s.pose for s in stops]) - plain_flown(cols)
    model = chain_price_s(CAM, leg_s, H_MAX, h, cols, chosen, COMPUTE_S)
    assert model == pytest.approx(flown, rel=0.05)
    if chosen == tuple(range(chosen[0], cols)) and chosen[0] in (0, cols - 1):
        # a run that ends the row, its low pass ending at an end of the row: no transit at all
        bare = (opening_descent_time_s(CAM, leg_s, H_MAX, h, COMPUTE_S)
                + (len(chosen) - 1) * chained_descent_time_s(CAM, leg_s, H_MAX, h, COMPUTE_S))
        assert bare == pytest.approx(flown, rel=0.05)


@pytest.mark.parametrize("h", [H1, H2])
def test_sequential_descent_price_matches_the_flown_mission(plain_flown, h):
    plan, rect = grid_field(3, 2)
    route = Route(plan, CAM, within=rect)
    stops, finished = walk(route, by_number({1: h}))  # an interior region: its next stop one footprint east
    assert len(finished) == 1
    flown = fly([s.pose for s in stops]) - plain_flown(3)
    assert descent_time_s(CAM, leg_s, H_MAX, h, COMPUTE_S) == pytest.approx(flown, rel=0.05)
    assert path_time_s([s.pose for s in stops], leg_s) > path_time_s(plan, leg_s)
