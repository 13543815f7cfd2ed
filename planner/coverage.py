"""Lawnmower coverage plans, descent sub-plans and the rectangle helpers that check them.

World frame as in sim.core.camera: x east, y north, z up; the field is [0, W] x [0, H].
All plans here fly yaw 0 (image right = east, image up = north), so a footprint is the
axis-aligned rectangle of size CameraModel.footprint(z) centred below the waypoint.

Coverage of a field (coverage_plan): a boustrophedon over the bounding box of the field's data
(its DataMask), rows along x from the north, alternating direction. Neighbouring footprints
overlap by 2 x margin_m and the outer ones reach past the data's edges by at least margin_m, so
that a capture up to margin_m off its waypoint (the flight's capture tolerance) still leaves no
ground unseen; the grid is centred on the box, with just enough columns and rows for that.
Waypoints whose footprint holds no data are left out (a WeedMap raster is half no-data), so the
plan flies the field, not its bounding box. margin_m = 0 is the paper's tiling without overlap.

Descent over a parent footprint (descent_plan): footprints of the lower altitude tile the
parent's footprint (clipped to the field) without overlap from a start corner; the last column
/ row may reach past the far edge. Inside the parent region the h_max image has already seen
everything, so no margin is needed there. Sub-waypoints without data are left out too.
"""
from __future__ import annotations

import math

from sim.core.camera import CameraModel
from sim.core.datamask import DataMask
from sim.core.geometry import Rect
from sim.core.pose import Pose

_CORNERS = ("nw", "ne", "sw", "se")
_COUNT_TOL = 1e-9


def footprint_rect(camera: CameraModel, waypoint: Pose) -> Rect:
    """Ground rectangle seen from a waypoint (nadir camera; yaw must be a multiple of pi/2)."""
    quarter = waypoint.yaw / (0.5 * math.pi)
    if abs(quarter - round(quarter)) > 1e-9:
        raise ValueError(f"footprint_rect: yaw must be a multiple of pi/2 for an axis-aligned footprint, got {waypoint.yaw!r}")
    fw, fh = camera.footprint(waypoint.z)
    if int(round(quarter)) % 2:
        fw, fh = fh, fw
    return Rect(waypoint.x - 0.5 * fw, waypoint.y - 0.5 * fh, waypoint.x + 0.5 * fw, waypoint.y + 0.5 * fh)


def overlap_area(a: Rect, b: Rect) -> float:
    """Area (m^2) shared by two rectangles; 0 when they only touch."""
    inter = a.intersection(b)
    return 0.0 if inter is None else inter.area


def covered_fraction(target: Rect, rects: list[Rect], samples: int = 200) -> float:
    """Fraction of `target` covered by the union of `rects`, on a samples x samples grid of cell centres.

    A sampled estimate (exact for union-of-grid tilings up to the grid resolution); used by tests.
    """
    if samples < 1:
        raise ValueError(f"samples must be >= 1, got {samples!r}")
    covered = 0
    for j in range(samples):
        y = target.y0 + (j + 0.5) * target.height / samples
        for i in range(samples):
            x = target.x0 + (i + 0.5) * target.width / samples
            if any(r.contains_point(x, y, tol=0.0) for r in rects):
                covered += 1
    return covered / (samples * samples)


def grid_counts(extent_m: float, footprint_m: float) -> int:
    """Number of footprints of size footprint_m needed to cover extent_m (at least one)."""
    if not (footprint_m > 0):
        raise ValueError(f"footprint size must be > 0 m, got {footprint_m!r}")
    if not (extent_m > 0):
        raise ValueError(f"extent to cover must be > 0 m, got {extent_m!r}")
    return max(1, math.ceil(extent_m / footprint_m - _COUNT_TOL))


def lawnmower_over_rect(
    camera: CameraModel, rect: Rect, altitude_m: float, start_corner: str = "nw", yaw: float = 0.0
) -> list[Pose]:
    """Boustrophedon waypoints at altitude_m whose footprints tile `rect` without overlap.

    The grid is anchored at `start_corner` ("nw", "ne", "sw" or "se"); the first row runs from
    that corner along x, the next row back, and so on towards the opposite edge.
    """
    if start_corner not in _CORNERS:
        raise ValueError(f"start_corner must be one of {_CORNERS}, got {start_corner!r}")
    if yaw != 0.0:
        raise ValueError(f"lawnmower plans fly yaw 0 (footprints axis-aligned), got yaw {yaw!r}")
    fw, fh = camera.footprint(altitude_m)
    ncols, nrows = grid_counts(rect.width, fw), grid_counts(rect.height, fh)
    north, west = start_corner[0] == "n", start_corner[1] == "w"
    xs = [rect.x0 + (i + 0.5) * fw for i in range(ncols)] if west else [rect.x1 - (i + 0.5) * fw for i in range(ncols)]
    ys = [rect.y1 - (j + 0.5) * fh for j in range(nrows)] if north else [rect.y0 + (j + 0.5) * fh for j in range(nrows)]
    plan: list[Pose] = []
    for j, y in enumerate(ys):
        row = xs if j % 2 == 0 else xs[::-1]
        plan.extend(Pose(x, y, altitude_m, yaw) for x in row)
    return plan


def centred_positions(lo: float, hi: float, footprint_m: float, margin_m: float) -> list[float]:
    """Footprint centres along one axis over [lo, hi]: spaced footprint - 2 margin, centred, the
    outer footprints reaching past lo and hi by at least margin_m."""
    spacing = footprint_m - 2.0 * margin_m
    if not (spacing > 0):
        raise ValueError(f"coverage margin {margin_m!r} m leaves no footprint of {footprint_m!r} m to tile with")
    n = max(1, math.ceil((hi - lo) / spacing - _COUNT_TOL))
    first = 0.5 * (lo + hi) - 0.5 * (n - 1) * spacing
    return [first + i * spacing for i in range(n)]


def coverage_plan(camera: CameraModel, data: DataMask, altitude_m: float, margin_m: float = 0.0) -> list[Pose]:
    """The field's coverage plan at altitude_m (see the module docstring); empty without data."""
    if not (margin_m >= 0):
        raise ValueError(f"coverage margin must be >= 0 m, got {margin_m!r}")
    box = data.bounds
    if box is None:
        return []
    fw, fh = camera.footprint(altitude_m)
    xs = centred_positions(box.x0, box.x1, fw, margin_m)
    ys = centred_positions(box.y0, box.y1, fh, margin_m)[::-1]  # north first
    plan: list[Pose] = []
    for j, y in enumerate(ys):
        row = xs if j % 2 == 0 else xs[::-1]
        plan.extend(Pose(x, y, altitude_m) for x in row)
    return [w for w in plan if data.any(footprint_rect(camera, w))]


def field_lawnmower(camera: CameraModel, width_m: float, height_m: float, altitude_m: float,
                    margin_m: float = 0.0) -> list[Pose]:
    """Coverage of a field with data everywhere in [0, width_m] x [0, height_m]."""
    if not (width_m > 0 and height_m > 0):
        raise ValueError(f"field size must be > 0 m, got width_m={width_m!r}, height_m={height_m!r}")
    return coverage_plan(camera, DataMask.everywhere(width_m, height_m), altitude_m, margin_m)


def _path_length(points: list[tuple[float, float, float]]) -> float:
    return sum(math.dist(a, b) for a, b in zip(points, points[1:]))


def descent_candidates(
    camera: CameraModel,
    parent: Pose,
    altitude_m: float,
    within: Rect | None = None,
    data: DataMask | None = None,
) -> list[tuple[str, list[Pose]]]:
    """The sub-lawnmowers over `parent`'s footprint that descent_plan chooses among: one per start
    corner, in the order nw, ne, sw, se (clipped to `within`, without no-data stops, as there)."""
    if not (altitude_m < parent.z):
        raise ValueError(f"descent altitude {altitude_m!r} m must be below the parent waypoint's {parent.z!r} m")
    rect = footprint_rect(camera, parent)
    if within is not None:
        clipped = rect.intersection(within)
        if clipped is None:
            raise ValueError(f"descent_plan: the footprint {rect} of the parent does not overlap {within}")
        rect = clipped
    out = []
    for corner in _CORNERS:
        sub = lawnmower_over_rect(camera, rect, altitude_m, corner)
        out.append((corner, sub if data is None else [w for w in sub if data.any(footprint_rect(camera, w))]))
    return out


def descent_plan(
    camera: CameraModel,
    parent: Pose,
    altitude_m: float,
    next_waypoint: Pose | None = None,
    within: Rect | None = None,
    data: DataMask | None = None,
) -> list[Pose]:
    """Sub-lawnmower at altitude_m covering the footprint of `parent` (a waypoint at a higher altitude).

    With `within` (the field's rectangle) only the part of the parent footprint inside it is
    covered: a parent at the field's far edge reaches past it, and looking closer at ground
    outside the field is wasted flight. With `data`, sub-waypoints whose footprint holds no data
    are left out for the same reason.

    Without `next_waypoint` it starts at the north-west corner.  With it, the start corner is the
    one whose sub-plan gives the shortest straight-line path parent -> sub-plan -> next_waypoint
    (ties keep the order nw, ne, sw, se), so the UAV leaves the region near where it goes next.
    """
    candidates = descent_candidates(camera, parent, altitude_m, within, data)
    if next_waypoint is None:
        return candidates[0][1]
    best: list[Pose] | None = None
    best_len = math.inf
    for _, sub in candidates:
        pts = [(parent.x, parent.y, parent.z)] + [(w.x, w.y, w.z) for w in sub]
        pts.append((next_waypoint.x, next_waypoint.y, next_waypoint.z))
        length = _path_length(pts)
        if length < best_len - 1e-9:
            best, best_len = sub, length
    assert best is not None
    return best
