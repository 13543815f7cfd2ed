"""Lawnmower coverage plans, descent sub-plans and the rectangle helpers that check them.

World frame as in sim.core.camera: x east, y north, z up; the field is [0, W] x [0, H].

Sweep direction. A plan flies along `direction_deg`, degrees counter-clockwise from east: the
lanes run along it and every image is taken at yaw = that direction (image right along the
lane), so a footprint is the rectangle of size CameraModel.footprint(z) centred below the
waypoint and turned by the yaw (footprint: a Rect at multiples of 90 degrees, else an
OrientedRect). Everything below is planned in the sweep frame (u along the lanes, v across,
"north" = +v) and turned into the world at the end; direction 0 is the north-up plan of the
paper. sweep_direction_deg(data) is the field's own direction: the one in which its data is
narrowest (sim.core.geometry.min_width_rect), which flies the fewest lanes.

Coverage of a field (coverage_plan): a boustrophedon over the extent of the field's data
(its DataMask) in the sweep frame, rows along u from +v, alternating direction. Neighbouring footprints
overlap by 2 x margin_m and the outer ones reach past the data's edges by at least margin_m, so
that a capture up to margin_m off its waypoint (the flight's capture tolerance) still leaves no
ground unseen; the grid is centred on the box, with just enough columns and rows for that.
Waypoints whose footprint holds no data are left out (a WeedMap raster is half no-data), so the
plan flies the field, not its bounding box. margin_m = 0 is the paper's tiling without overlap.

Descent over a parent footprint (descent_plan): footprints of the lower altitude, at the
parent's yaw, tile the parent's footprint (clipped to the field: the extent, in the parent's
frame, of the part inside the field) without overlap from a start corner; the last column
/ row may reach past the far edge. Inside the parent region the h_max image has already seen
everything, so no margin is needed there. Sub-waypoints without data are left out too.
"""
from __future__ import annotations

import math

import numpy as np

from sim.core.camera import CameraModel
from sim.core.datamask import DataMask
from sim.core.geometry import OrientedRect, Rect, clip_to_rect, extent_along, min_width_rect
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


def _axis_aligned(yaw: float) -> bool:
    quarter = yaw / (0.5 * math.pi)
    return abs(quarter - round(quarter)) <= 1e-9


def footprint(camera: CameraModel, waypoint: Pose) -> Rect | OrientedRect:
    """Ground seen from a waypoint at any yaw: a Rect when the yaw is a multiple of pi/2, else
    the OrientedRect of the footprint turned by the yaw."""
    if _axis_aligned(waypoint.yaw):
        return footprint_rect(camera, waypoint)
    fw, fh = camera.footprint(waypoint.z)
    return OrientedRect(waypoint.x, waypoint.y, fw, fh, waypoint.yaw)


def to_world(u: float, v: float, z: float, angle: float, origin: tuple[float, float] = (0.0, 0.0)) -> Pose:
    """The pose at sweep-frame (u, v) (frame turned by `angle` about `origin`), flying yaw `angle`."""
    c, s = math.cos(angle), math.sin(angle)
    return Pose(origin[0] + u * c - v * s, origin[1] + u * s + v * c, z, angle)


def sweep_direction_deg(data: DataMask) -> float:
    """The field's own sweep direction (degrees from east, in [-90, 90)): lanes along the
    direction in which its data is narrowest; 0 for a field with no data or no area."""
    corners = data.extreme_corners()
    try:
        return math.degrees(min_width_rect(corners).angle)
    except ValueError:
        return 0.0


def sweep_extent(data: DataMask, direction_deg: float = 0.0) -> OrientedRect | None:
    """The smallest rectangle along `direction_deg` holding the field's data (None without data)."""
    corners = data.extreme_corners()
    if not len(corners):
        return None
    return extent_along(corners, math.radians(direction_deg))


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


def coverage_plan(camera: CameraModel, data: DataMask, altitude_m: float, margin_m: float = 0.0,
                  direction_deg: float = 0.0) -> list[Pose]:
    """The field's coverage plan at altitude_m along direction_deg (see the module docstring);
    empty without data."""
    if not (margin_m >= 0):
        raise ValueError(f"coverage margin must be >= 0 m, got {margin_m!r}")
    if not math.isfinite(direction_deg):
        raise ValueError(f"coverage direction_deg must be finite, got {direction_deg!r}")
    angle = math.radians(direction_deg)
    # the data's extent in sweep-frame coordinates about the world origin (direction 0: data.bounds itself)
    if angle == 0.0:
        box = data.bounds
        if box is None:
            return []
        u0, u1, v0, v1 = box.x0, box.x1, box.y0, box.y1
    else:
        extent = sweep_extent(data, direction_deg)
        if extent is None:
            return []
        c, s = math.cos(angle), math.sin(angle)
        mu, mv = extent.cx * c + extent.cy * s, -extent.cx * s + extent.cy * c
        u0, u1 = mu - 0.5 * extent.width, mu + 0.5 * extent.width
        v0, v1 = mv - 0.5 * extent.height, mv + 0.5 * extent.height
    fw, fh = camera.footprint(altitude_m)
    us = centred_positions(u0, u1, fw, margin_m)
    vs = centred_positions(v0, v1, fh, margin_m)[::-1]  # "north" (+v) first
    plan: list[Pose] = []
    for j, v in enumerate(vs):
        row = us if j % 2 == 0 else us[::-1]
        plan.extend(to_world(u, v, altitude_m, angle) for u in row)
    return [w for w in plan if data.any(footprint(camera, w))]


def field_lawnmower(camera: CameraModel, width_m: float, height_m: float, altitude_m: float,
                    margin_m: float = 0.0, direction_deg: float = 0.0) -> list[Pose]:
    """Coverage of a field with data everywhere in [0, width_m] x [0, height_m]."""
    if not (width_m > 0 and height_m > 0):
        raise ValueError(f"field size must be > 0 m, got width_m={width_m!r}, height_m={height_m!r}")
    return coverage_plan(camera, DataMask.everywhere(width_m, height_m), altitude_m, margin_m, direction_deg)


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
    if not _axis_aligned(parent.yaw):
        return _turned_descent_candidates(camera, parent, altitude_m, within, data)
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


def _turned_descent_candidates(camera: CameraModel, parent: Pose, altitude_m: float, within: Rect | None,
                               data: DataMask | None) -> list[tuple[str, list[Pose]]]:
    """descent_candidates for a parent flown at a yaw: planned in the parent's frame (centred on
    it, u along its yaw), over the frame's extent of the parent footprint's part inside `within`."""
    region = footprint(camera, parent)
    fw, fh = region.width, region.height
    local = Rect(-0.5 * fw, -0.5 * fh, 0.5 * fw, 0.5 * fh)
    if within is not None:
        inside = clip_to_rect(region.corners(), within)
        if len(inside) < 3:
            raise ValueError(f"descent_plan: the footprint {region} of the parent does not overlap {within}")
        u, v = region.to_local(inside[:, 0], inside[:, 1])
        clipped = Rect.around(np.stack([u, v], axis=1)).intersection(local)
        if clipped is None:
            raise ValueError(f"descent_plan: the footprint {region} of the parent does not overlap {within}")
        local = clipped
    out = []
    for corner in _CORNERS:
        sub = [to_world(w.x, w.y, w.z, parent.yaw, (parent.x, parent.y))
               for w in lawnmower_over_rect(camera, local, altitude_m, corner)]
        out.append((corner, sub if data is None else [w for w in sub if data.any(footprint(camera, w))]))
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
