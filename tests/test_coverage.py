import itertools
import math

import numpy as np
import pytest

from planner.coverage import (
    coverage_plan,
    covered_fraction,
    descent_plan,
    field_lawnmower,
    footprint_rect,
    lawnmower_over_rect,
    overlap_area,
)
from sim.core.camera import CameraModel
from sim.core.datamask import DataMask
from sim.core.geometry import Rect
from sim.core.pose import Pose

CAM = CameraModel()
H_MAX = CAM.altitude_for_gsd(0.03)  # footprint 14.4 m x 10.8 m


def _assert_no_overlap(rects):
    for a, b in itertools.combinations(rects, 2):
        assert overlap_area(a, b) == pytest.approx(0.0, abs=1e-9)


def test_rect_helpers():
    a, b = Rect(0, 0, 2, 2), Rect(1, 1, 3, 4)
    assert overlap_area(a, b) == pytest.approx(1.0)
    assert overlap_area(a, Rect(2, 0, 3, 2)) == 0.0  # touching only
    assert covered_fraction(a, [Rect(0, 0, 1, 2)], samples=20) == pytest.approx(0.5)
    with pytest.raises(ValueError):
        Rect(1, 0, 0, 1)


def test_footprint_rect_matches_camera():
    r = footprint_rect(CAM, Pose(10.0, 20.0, H_MAX))
    fw, fh = CAM.footprint(H_MAX)
    assert (r.width, r.height) == pytest.approx((fw, fh))
    assert r.centre == pytest.approx((10.0, 20.0))
    rot = footprint_rect(CAM, Pose(0.0, 0.0, H_MAX, yaw=math.pi / 2))
    assert (rot.width, rot.height) == pytest.approx((fh, fw))
    with pytest.raises(ValueError):
        footprint_rect(CAM, Pose(0.0, 0.0, H_MAX, yaw=0.3))


@pytest.mark.parametrize("size", [(50.0, 30.0), (43.2, 32.4), (10.0, 60.0), (3.0, 3.0)])
def test_field_lawnmower_covers_without_overlap(size):
    w, h = size
    plan = field_lawnmower(CAM, w, h, H_MAX)
    rects = [footprint_rect(CAM, p) for p in plan]
    _assert_no_overlap(rects)
    field = Rect(0, 0, w, h)
    assert covered_fraction(field, rects, samples=60) == 1.0
    fw, fh = CAM.footprint(H_MAX)
    assert len(plan) == math.ceil(w / fw - 1e-9) * math.ceil(h / fh - 1e-9)
    # every footprint touches the field (no wasted waypoints), and the grid is centred on it
    assert all(overlap_area(r, field) > 0 for r in rects)
    assert all(p.z == H_MAX and p.yaw == 0.0 for p in plan)
    assert min(r.x0 for r in rects) == pytest.approx(w - max(r.x1 for r in rects))
    assert min(r.y0 for r in rects) == pytest.approx(h - max(r.y1 for r in rects))


def test_exact_multiple_has_no_overhang():
    fw, fh = CAM.footprint(H_MAX)
    plan = field_lawnmower(CAM, 3 * fw, 2 * fh, H_MAX)
    assert len(plan) == 6
    union_area = sum(footprint_rect(CAM, p).area for p in plan)
    assert union_area == pytest.approx(6 * fw * fh)
    assert min(footprint_rect(CAM, p).x0 for p in plan) == pytest.approx(0.0)
    assert max(footprint_rect(CAM, p).x1 for p in plan) == pytest.approx(3 * fw)


def test_boustrophedon_order_from_north_west():
    plan = field_lawnmower(CAM, 40.0, 30.0, H_MAX)  # 3 columns x 3 rows
    fw, fh = CAM.footprint(H_MAX)
    assert (plan[0].x, plan[0].y) == pytest.approx((20.0 - fw, 15.0 + fh))  # the north-west cell of the centred grid
    rows = [plan[i : i + 3] for i in range(0, 9, 3)]
    for j, row in enumerate(rows):
        ys = {round(p.y, 9) for p in row}
        assert len(ys) == 1  # rows along x
        xs = [p.x for p in row]
        assert xs == sorted(xs, reverse=(j % 2 == 1))
    assert rows[0][0].y > rows[1][0].y > rows[2][0].y  # north to south
    # consecutive waypoints are neighbours: each step is one footprint
    for a, b in zip(plan, plan[1:]):
        step = (abs(a.x - b.x), abs(a.y - b.y))
        assert step == pytest.approx((fw, 0.0)) or step == pytest.approx((0.0, fh))


def test_narrow_field_single_column():
    plan = field_lawnmower(CAM, 5.0, 40.0, H_MAX)
    assert len({p.x for p in plan}) == 1 and plan[0].x == pytest.approx(2.5)


def test_margin_keeps_coverage_when_captures_are_off_their_waypoints():
    """Footprints overlap by 2 margin and reach past the field by margin: captures up to margin
    off their waypoints still see every point of the field."""
    margin = 0.1
    w, h = 60.0, 40.0
    plan = field_lawnmower(CAM, w, h, H_MAX, margin_m=margin)
    fw, fh = CAM.footprint(H_MAX)
    assert len({round(p.x, 6) for p in plan}) == math.ceil(w / (fw - 2 * margin))
    rng = np.random.default_rng(0)
    field = Rect(0, 0, w, h)
    for _ in range(5):
        shifted = []
        for p in plan:
            d = rng.uniform(-1, 1, 2)
            d *= margin / max(np.linalg.norm(d), 1e-12)  # a capture exactly margin away, any direction
            shifted.append(footprint_rect(CAM, Pose(p.x + d[0], p.y + d[1], p.z)))
        assert covered_fraction(field, shifted, samples=120) == 1.0
    a, b = footprint_rect(CAM, plan[0]), footprint_rect(CAM, plan[1])
    assert a.x1 - b.x0 == pytest.approx(2 * margin)  # neighbours overlap by twice the margin
    with pytest.raises(ValueError, match="margin"):
        field_lawnmower(CAM, w, h, H_MAX, margin_m=8.0)


def test_a_one_pixel_field_gets_one_waypoint_over_it():
    plan = field_lawnmower(CAM, 0.005, 0.005, H_MAX, margin_m=0.1)
    assert len(plan) == 1 and (plan[0].x, plan[0].y) == pytest.approx((0.0025, 0.0025))


def test_coverage_skips_waypoints_without_data():
    # an L-shaped field in a 60 m x 40 m raster: data only in the west 20 m and the south 12 m
    cell = 0.5
    cells = np.zeros((80, 120), bool)
    cells[:, :40] = True
    cells[56:, :] = True
    data = DataMask(cells, cell, 60.0, 40.0)
    plan = coverage_plan(CAM, data, H_MAX, margin_m=0.1)
    full = field_lawnmower(CAM, 60.0, 40.0, H_MAX, margin_m=0.1)
    assert len(plan) < len(full)
    assert all(data.any(footprint_rect(CAM, p)) for p in plan)
    assert all(p in plan for p in full if data.any(footprint_rect(CAM, p)))  # only no-data stops are dropped
    # every data cell is still seen
    rects = [footprint_rect(CAM, p) for p in plan]
    ys, xs = np.nonzero(cells)
    for r, c in zip(ys[::97], xs[::97]):
        x, y = (c + 0.5) * cell, 40.0 - (r + 0.5) * cell
        assert any(rc.contains_point(x, y) for rc in rects)
    assert coverage_plan(CAM, DataMask(np.zeros((4, 4), bool), 1.0, 4.0, 4.0), H_MAX) == []


@pytest.mark.parametrize("gsd", [0.01, 0.015, 0.02, 0.025])
def test_descent_plan_covers_parent(gsd):
    parent = Pose(7.2, 24.6, H_MAX)
    h = CAM.altitude_for_gsd(gsd)
    sub = descent_plan(CAM, parent, h)
    rects = [footprint_rect(CAM, p) for p in sub]
    _assert_no_overlap(rects)
    target = footprint_rect(CAM, parent)
    assert covered_fraction(target, rects, samples=60) == 1.0
    assert all(p.z == pytest.approx(h) for p in sub)
    assert all(overlap_area(r, target) > 0 for r in rects)


def test_descent_plan_within_the_field_covers_only_the_inside_part():
    # a 60 m field: the fifth 14.4 m column reaches to 72 m; a descent there covers x <= 60 m only
    field = Rect(0.0, 0.0, 60.0, 40.0)
    parent = field_lawnmower(CAM, 60.0, 40.0, H_MAX)[4]
    h = CAM.altitude_for_gsd(0.01)
    full = descent_plan(CAM, parent, h)
    sub = descent_plan(CAM, parent, h, within=field)
    inside = footprint_rect(CAM, parent).intersection(field)
    rects = [footprint_rect(CAM, p) for p in sub]
    _assert_no_overlap(rects)
    assert covered_fraction(inside, rects, samples=60) == 1.0
    assert len(sub) < len(full)
    assert all(overlap_area(r, inside) > 0 for r in rects)
    with pytest.raises(ValueError, match="does not overlap"):
        descent_plan(CAM, Pose(100.0, 100.0, H_MAX), h, within=field)


def test_descent_plan_rejects_higher_altitude():
    with pytest.raises(ValueError):
        descent_plan(CAM, Pose(0, 0, 10.0), 12.0)


def test_lawnmower_corner_variants_cover():
    rect = Rect(0, 0, 20, 15)
    h = CAM.altitude_for_gsd(0.02)
    for corner in ("nw", "ne", "sw", "se"):
        sub = lawnmower_over_rect(CAM, rect, h, corner)
        rects = [footprint_rect(CAM, p) for p in sub]
        _assert_no_overlap(rects)
        assert covered_fraction(rect, rects, samples=40) == 1.0
    with pytest.raises(ValueError):
        lawnmower_over_rect(CAM, rect, h, "north")
