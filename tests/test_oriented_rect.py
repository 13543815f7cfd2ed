"""OrientedRect and the minimum-width direction (rotating calipers): pure geometry, no PyBullet."""
import math

import numpy as np
import pytest

from sim.core.geometry import OrientedRect, Rect, clip_to_rect, convex_hull, extent_along, min_width_rect


def _rect_points(cx, cy, w, h, angle_deg, n=7):
    """Points filling a w x h rectangle turned by angle_deg about (cx, cy), corners included."""
    a = math.radians(angle_deg)
    u, v = np.meshgrid(np.linspace(-w / 2, w / 2, n), np.linspace(-h / 2, h / 2, n))
    u, v = u.ravel(), v.ravel()
    return np.stack([cx + u * math.cos(a) - v * math.sin(a), cy + u * math.sin(a) + v * math.cos(a)], axis=1)


@pytest.mark.parametrize("angle", [-80.0, -45.0, 0.0, 17.0, 45.0, 63.5])
def test_rotated_rectangle_recovers_its_angle_and_size(angle):
    r = min_width_rect(_rect_points(40.0, 25.0, 60.0, 12.0, angle))
    assert math.degrees(r.angle) == pytest.approx(angle, abs=1e-6)
    assert (r.width, r.height) == pytest.approx((60.0, 12.0), abs=1e-6)
    assert r.centre == pytest.approx((40.0, 25.0), abs=1e-6)


def test_angle_is_folded_into_half_turn():
    # a strip along 120 degrees is the same lanes as one along -60
    r = min_width_rect(_rect_points(0.0, 0.0, 50.0, 5.0, 120.0))
    assert math.degrees(r.angle) == pytest.approx(-60.0, abs=1e-6)
    # a strip along north: -90 (folded), its lanes north-south
    assert math.degrees(min_width_rect(_rect_points(0.0, 0.0, 5.0, 50.0, 0.0)).angle) == pytest.approx(-90.0)


def test_square_and_wide_box_keep_north_up():
    assert min_width_rect(_rect_points(5.0, 5.0, 10.0, 10.0, 0.0)).angle == 0.0
    r = min_width_rect(np.array([[0, 0], [100, 0], [100, 60], [0, 60]], float))
    assert r.angle == 0.0 and (r.width, r.height) == (100.0, 60.0)


def test_triangle_width_is_its_smallest_altitude():
    tri = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 4.0]])
    r = min_width_rect(tri)
    hyp = math.hypot(10.0, 4.0)
    assert r.height == pytest.approx(40.0 / hyp)  # 2 * area / longest side
    assert r.width == pytest.approx(hyp)
    assert OrientedRect(r.cx, r.cy, r.width + 1e-6, r.height + 1e-6, r.angle).inside(tri[:, 0], tri[:, 1]).all()


@pytest.mark.parametrize("points", [np.zeros((0, 2)), np.array([[1.0, 1.0]]), np.array([[0, 0], [1, 1], [2, 2.0]]),
                                    np.array([[1.0, 2.0], [1.0, 2.0], [1.0, 2.0], [1.0, 2.0]])])
def test_degenerate_points_fail_clearly(points):
    with pytest.raises(ValueError, match="span no area"):
        min_width_rect(points)


def test_bad_shape_and_nan_fail_clearly():
    with pytest.raises(ValueError, match="N x 2"):
        min_width_rect(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="finite"):
        min_width_rect(np.array([[0, 0], [1, 0], [0, np.nan]]))


def test_convex_hull_drops_inner_and_collinear_points():
    pts = np.array([[0, 0], [2, 0], [4, 0], [4, 4], [0, 4], [2, 2], [1, 3]], float)
    hull = convex_hull(pts)
    assert sorted(map(tuple, hull)) == [(0, 0), (0, 4), (4, 0), (4, 4)]


def test_oriented_rect_inside_corners_and_bounds():
    r = OrientedRect(10.0, 5.0, 4.0, 2.0, math.radians(90.0))  # width along north
    assert r.inside(np.array([10.0, 10.0, 11.2]), np.array([6.9, 3.1, 5.0])).tolist() == [True, True, False]
    b = r.bounds
    assert (b.x0, b.y0, b.x1, b.y1) == pytest.approx((9.0, 3.0, 11.0, 7.0))
    assert extent_along(r.corners(), r.angle).width == pytest.approx(4.0)


def test_oriented_rect_overlap_and_clip():
    r = OrientedRect(0.0, 0.0, 2.0, 2.0, math.radians(45.0))  # a diamond reaching 1.414 along the axes
    assert r.overlaps(Rect(1.0, -0.1, 2.0, 0.1))
    assert not r.overlaps(Rect(0.8, 0.8, 2.0, 2.0))  # inside the bounding box, outside the diamond
    assert r.intersection(Rect(5, 5, 6, 6)) is None
    clipped = r.intersection(Rect(0.0, -5.0, 5.0, 5.0))
    assert clipped.inside(np.array([-0.5, 0.5]), np.array([0.0, 0.0])).tolist() == [False, True]
    poly = clip_to_rect(r.corners(), Rect(0.0, -5.0, 5.0, 5.0))
    area = 0.5 * abs(np.dot(poly[:, 0], np.roll(poly[:, 1], 1)) - np.dot(poly[:, 1], np.roll(poly[:, 0], 1)))
    assert area == pytest.approx(2.0)
    assert len(clip_to_rect(r.corners(), Rect(3, 3, 4, 4))) == 0


def test_oriented_rect_rejects_bad_values():
    with pytest.raises(ValueError, match="width and height"):
        OrientedRect(0, 0, -1, 1, 0)
    with pytest.raises(ValueError, match="angle"):
        OrientedRect(0, 0, 1, 1, math.inf)


def test_rect_around_points_with_a_margin():
    pts = np.array([[1.0, 2.0], [3.5, -1.0], [2.0, 4.0]])
    assert Rect.around(pts) == Rect(1.0, -1.0, 3.5, 4.0)
    assert Rect.around(pts, 0.5) == Rect(0.5, -1.5, 4.0, 4.5)
    assert all(type(v) is float for v in (Rect.around(pts).x0, Rect.around(pts).y1))
