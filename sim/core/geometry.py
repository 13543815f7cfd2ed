"""One rectangle for every stage: ground regions, footprints, field extents (world metres).

Rect is axis-aligned (north-up footprints, field extents). OrientedRect is the same rectangle
turned by an angle: the footprint of an image taken at a yaw, the extent of a field in the frame
of its sweep. min_width_rect finds the turn that makes a point set narrowest (rotating calipers
on its convex hull): the direction a coverage planner sweeps along so that it flies the fewest
lanes (Cabreira, Brisolara and Ferreira 2019, "Survey on coverage path planning with UAVs").
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Rect:
    """Axis-aligned ground rectangle [x0, x1] x [y0, y1] in world metres."""

    x0: float
    y0: float
    x1: float
    y1: float

    def __post_init__(self) -> None:
        if not (self.x1 >= self.x0 and self.y1 >= self.y0):
            raise ValueError(f"Rect needs x0 <= x1 and y0 <= y1, got {self}")

    @classmethod
    def around(cls, points: np.ndarray, margin: float = 0.0) -> "Rect":
        """The axis-aligned box around N x 2 world points, grown by `margin` metres on every side."""
        pts = np.asarray(points, dtype=float)
        lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
        return cls(float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def height(self) -> float:
        return self.y1 - self.y0

    @property
    def area(self) -> float:
        return self.width * self.height

    @property
    def centre(self) -> tuple[float, float]:
        return 0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1)

    def intersection(self, other: "Rect") -> "Rect | None":
        x0, y0 = max(self.x0, other.x0), max(self.y0, other.y0)
        x1, y1 = min(self.x1, other.x1), min(self.y1, other.y1)
        if x1 <= x0 or y1 <= y0:
            return None
        return Rect(x0, y0, x1, y1)

    def contains_point(self, x: float, y: float, tol: float = 1e-9) -> bool:
        return self.x0 - tol <= x <= self.x1 + tol and self.y0 - tol <= y <= self.y1 + tol

    def inside(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Which of the points (broadcast x, y) lie inside, half-open: [x0, x1) x [y0, y1)."""
        return (x >= self.x0) & (x < self.x1) & (y >= self.y0) & (y < self.y1)

    def as_dict(self) -> dict[str, float]:
        return {"x0": self.x0, "y0": self.y0, "x1": self.x1, "y1": self.y1}


@dataclass(frozen=True)
class OrientedRect:
    """Rectangle of `width` x `height` (m) centred on (cx, cy), its width axis u at `angle` rad
    counter-clockwise from east (v, its height axis, 90 degrees further), optionally clipped to
    the axis-aligned `within` (a footprint reaching past the field's edge).

    The footprint of a nadir image taken at yaw `angle` is one: image right is +u, image up +v.
    """

    cx: float
    cy: float
    width: float
    height: float
    angle: float
    within: Rect | None = None

    def __post_init__(self) -> None:
        for name in ("cx", "cy", "width", "height", "angle"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"OrientedRect.{name} must be finite, got {getattr(self, name)!r}")
        if not (self.width >= 0 and self.height >= 0):
            raise ValueError(f"OrientedRect needs width and height >= 0, got {self.width!r} x {self.height!r}")

    @property
    def axes(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """World directions of u (the width axis) and v (the height axis)."""
        c, s = math.cos(self.angle), math.sin(self.angle)
        return (c, s), (-s, c)

    def to_local(self, x, y):
        """(u, v) of world points relative to the centre (arrays or floats)."""
        (ux, uy), (vx, vy) = self.axes
        dx, dy = x - self.cx, y - self.cy
        return dx * ux + dy * uy, dx * vx + dy * vy

    def corners(self) -> np.ndarray:
        """4 x 2 world corners, counter-clockwise from (-u, -v) (unclipped)."""
        (ux, uy), (vx, vy) = self.axes
        hw, hh = 0.5 * self.width, 0.5 * self.height
        return np.array([[self.cx + a * hw * ux + b * hh * vx, self.cy + a * hw * uy + b * hh * vy]
                         for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))])

    @property
    def centre(self) -> tuple[float, float]:
        return self.cx, self.cy

    @property
    def bounds(self) -> Rect:
        """The axis-aligned rectangle around it (clipped to `within`)."""
        box = Rect.around(self.corners())
        if self.within is not None:
            box = box.intersection(self.within) or Rect(box.x0, box.y0, box.x0, box.y0)
        return box

    def inside(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Which of the points (broadcast x, y) lie inside, half-open along u and v (and in `within`)."""
        u, v = self.to_local(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        hw, hh = 0.5 * self.width, 0.5 * self.height
        out = (u >= -hw) & (u < hw) & (v >= -hh) & (v < hh)
        return out & self.within.inside(x, y) if self.within is not None else out

    def contains_point(self, x: float, y: float, tol: float = 1e-9) -> bool:
        u, v = self.to_local(x, y)
        inside = abs(u) <= 0.5 * self.width + tol and abs(v) <= 0.5 * self.height + tol
        return inside and (self.within is None or self.within.contains_point(x, y, tol))

    def overlaps(self, rect: Rect) -> bool:
        """Whether it shares area with an axis-aligned rectangle (separating axes; `within` ignored)."""
        if rect.width <= 0 or rect.height <= 0:
            return False
        c = self.corners()
        if c[:, 0].max() <= rect.x0 or c[:, 0].min() >= rect.x1 or c[:, 1].max() <= rect.y0 or c[:, 1].min() >= rect.y1:
            return False
        (ux, uy), (vx, vy) = self.axes
        du, dv = self.to_local(rect.centre[0], rect.centre[1])
        hw, hh = 0.5 * rect.width, 0.5 * rect.height
        reach_u = hw * abs(ux) + hh * abs(uy)
        reach_v = hw * abs(vx) + hh * abs(vy)
        return abs(du) < 0.5 * self.width + reach_u and abs(dv) < 0.5 * self.height + reach_v

    def intersection(self, other: Rect) -> OrientedRect | None:
        """Itself clipped to an axis-aligned rectangle; None when they share no area."""
        within = other if self.within is None else self.within.intersection(other)
        if within is None or not self.overlaps(within):
            return None
        return OrientedRect(self.cx, self.cy, self.width, self.height, self.angle, within)

    def as_dict(self) -> dict[str, float]:
        return {"cx": self.cx, "cy": self.cy, "width": self.width, "height": self.height,
                "angle_deg": math.degrees(self.angle)}


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull of N x 2 points (Andrew's monotone chain); collinear points dropped."""
    pts = np.unique(np.asarray(points, dtype=np.float64).reshape(-1, 2), axis=0)  # sorted by x, then y
    if len(pts) < 3:
        return pts

    def half(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for px, py in seq:  # plain floats: ten times faster than indexing numpy rows
            while len(out) >= 2 and (out[-1][0] - out[-2][0]) * (py - out[-2][1]) \
                    - (out[-1][1] - out[-2][1]) * (px - out[-2][0]) <= 0:
                out.pop()
            out.append((px, py))
        return out

    seq = [(float(x), float(y)) for x, y in pts]
    lower, upper = half(seq), half(seq[::-1])
    return np.array(lower[:-1] + upper[:-1])


MIN_WIDTH_TIE = 1e-9
"""Relative width within which two directions count as equally narrow (the one nearer east wins)."""


def min_width_rect(points: np.ndarray) -> OrientedRect:
    """The narrowest enclosing rectangle of a point set over all directions: its u axis lies along
    the hull edge whose perpendicular extent (the rectangle's height) is smallest.

    Rotating calipers: the minimum-width direction of a convex polygon is parallel to one of its
    edges, so every edge is tried. The angle is folded into [-90, 90) degrees (a lane flown either
    way is the same lane); among equally narrow edges the one nearest east wins, so an
    axis-aligned rectangle or a square keeps the north-up sweep (angle 0).
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
        raise ValueError(f"min_width_rect: points must be an N x 2 array of finite (x, y), got shape {pts.shape}")
    hull = convex_hull(pts)
    if len(hull) < 3:
        raise ValueError(f"min_width_rect: the {len(pts)} points span no area (fewer than 3 distinct or all "
                         "collinear): no direction to sweep along")
    best: tuple[float, float, float] | None = None  # (height, |angle|, angle)
    for i in range(len(hull)):
        dx, dy = hull[(i + 1) % len(hull)] - hull[i]
        angle = math.atan2(dy, dx)
        angle = (angle + 0.5 * math.pi) % math.pi - 0.5 * math.pi  # [-pi/2, pi/2)
        c, s = math.cos(angle), math.sin(angle)
        v = -hull[:, 0] * s + hull[:, 1] * c
        height = float(v.max() - v.min())
        key = (height, abs(angle), angle)
        if best is None or height < best[0] * (1 - MIN_WIDTH_TIE) or (
                height <= best[0] * (1 + MIN_WIDTH_TIE) and abs(angle) < best[1] - 1e-12):
            best = key
    assert best is not None
    return extent_along(hull, best[2])


def extent_along(points: np.ndarray, angle: float) -> OrientedRect:
    """The smallest rectangle with its u axis at `angle` (rad) that holds every point."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if not len(pts):
        raise ValueError("extent_along: no points")
    c, s = math.cos(angle), math.sin(angle)
    u = pts[:, 0] * c + pts[:, 1] * s
    v = -pts[:, 0] * s + pts[:, 1] * c
    u0, u1, v0, v1 = float(u.min()), float(u.max()), float(v.min()), float(v.max())
    mu, mv = 0.5 * (u0 + u1), 0.5 * (v0 + v1)
    return OrientedRect(mu * c - mv * s, mu * s + mv * c, u1 - u0, v1 - v0, angle)


def clip_to_rect(polygon: np.ndarray, rect: Rect) -> np.ndarray:
    """The part of a convex polygon (N x 2, either winding) inside an axis-aligned rectangle
    (Sutherland-Hodgman); an empty 0 x 2 array when nothing is left."""
    out = [tuple(p) for p in np.asarray(polygon, dtype=np.float64).reshape(-1, 2)]
    # each edge of the rectangle: (axis, bound, keep points on the side >= bound if sign > 0)
    for axis, bound, sign in ((0, rect.x0, 1), (0, rect.x1, -1), (1, rect.y0, 1), (1, rect.y1, -1)):
        if not out:
            break
        src, out = out, []
        for i, cur in enumerate(src):
            prev = src[i - 1]
            cur_in, prev_in = sign * (cur[axis] - bound) >= 0, sign * (prev[axis] - bound) >= 0
            if cur_in != prev_in:
                t = (bound - prev[axis]) / (cur[axis] - prev[axis])
                out.append(tuple(prev[j] + t * (cur[j] - prev[j]) for j in range(2)))
            if cur_in:
                out.append(cur)
    return np.array(out, dtype=np.float64).reshape(-1, 2)
