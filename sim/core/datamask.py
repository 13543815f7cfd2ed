"""Where a field has data: a coarse boolean grid over the ground, queried by rectangle.

Real orthomosaics are mostly no-data around an irregular field (about half of each WeedMap
raster). A mission planner flies the field, not its bounding box: a waypoint whose footprint
holds no labelled ground is not worth a stop. The mask comes from the label raster (label !=
IGNORE) or from a boundary polygon, and answers "is there any data in this rectangle?" in O(1)
through a summed-area table.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.core.geometry import OrientedRect, Rect

DEFAULT_CELL_M = 0.05


@dataclass(frozen=True, eq=False)
class DataMask:
    """cells[r, c] is True where ground cell (c, r) holds data; row 0 is the north edge.

    Cell (c, r) covers x in [c * cell_m, (c + 1) * cell_m) and y in
    [height_m - (r + 1) * cell_m, height_m - r * cell_m).
    """

    cells: np.ndarray
    cell_m: float
    width_m: float
    height_m: float

    def __post_init__(self) -> None:
        if self.cells.ndim != 2 or self.cells.dtype != bool:
            raise ValueError(f"DataMask cells must be a 2-D bool array, got {self.cells.shape} {self.cells.dtype}")
        if not (self.cell_m > 0 and self.width_m > 0 and self.height_m > 0):
            raise ValueError(f"DataMask needs cell_m, width_m, height_m > 0, got {self.cell_m}, {self.width_m}, {self.height_m}")
        sat = np.zeros((self.cells.shape[0] + 1, self.cells.shape[1] + 1), dtype=np.int64)
        np.cumsum(np.cumsum(self.cells, axis=0), axis=1, out=sat[1:, 1:])
        object.__setattr__(self, "_sat", sat)

    @classmethod
    def everywhere(cls, width_m: float, height_m: float) -> "DataMask":
        """A field with data everywhere in its rectangle (a procedural field)."""
        return cls(np.ones((1, 1), bool), max(width_m, height_m), width_m, height_m)

    @classmethod
    def from_labels(cls, labels: np.ndarray, gsd_m: float, ignore: int, cell_m: float = DEFAULT_CELL_M) -> "DataMask":
        """Cells holding at least one labelled pixel (label != ignore) of a label raster."""
        h, w = labels.shape
        k = max(1, int(round(cell_m / gsd_m)))
        gh, gw = -(-h // k), -(-w // k)
        valid = labels != ignore
        padded = np.zeros((gh * k, gw * k), bool)
        padded[:h, :w] = valid
        cells = padded.reshape(gh, k, gw, k).any(axis=(1, 3))
        return cls(cells, k * gsd_m, w * gsd_m, h * gsd_m)

    @classmethod
    def from_polygon(cls, vertices_m: np.ndarray, width_m: float, height_m: float,
                     cell_m: float = DEFAULT_CELL_M) -> "DataMask":
        """Cells whose centre lies inside a polygon (world metres, any orientation, even-odd rule)."""
        poly = np.asarray(vertices_m, dtype=float)
        if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3 or not np.all(np.isfinite(poly)):
            raise ValueError(f"boundary polygon must be at least 3 finite (x, y) vertices, got shape {poly.shape}")
        gw, gh = max(1, math.ceil(width_m / cell_m)), max(1, math.ceil(height_m / cell_m))
        xs = (np.arange(gw) + 0.5) * cell_m
        ys = height_m - (np.arange(gh) + 0.5) * cell_m
        return cls(points_in_polygon(xs[None, :], ys[:, None], poly), cell_m, width_m, height_m)

    def _index_range(self, rect: Rect) -> tuple[int, int, int, int] | None:
        """Rows and columns [r0, r1) x [c0, c1) of the cells the rectangle overlaps (None: none)."""
        gh, gw = self.cells.shape
        c0 = max(0, math.floor(rect.x0 / self.cell_m))
        c1 = min(gw, math.ceil(rect.x1 / self.cell_m))
        r0 = max(0, math.floor((self.height_m - rect.y1) / self.cell_m))
        r1 = min(gh, math.ceil((self.height_m - rect.y0) / self.cell_m))
        if c1 <= c0 or r1 <= r0:
            return None
        return r0, r1, c0, c1

    def count(self, rect: Rect | OrientedRect) -> int:
        """Data cells the rectangle overlaps (an OrientedRect: cells sharing area with it, exactly)."""
        if isinstance(rect, OrientedRect):
            return self._count_oriented(rect)
        idx = self._index_range(rect)
        if idx is None:
            return 0
        r0, r1, c0, c1 = idx
        s = self._sat
        return int(s[r1, c1] - s[r0, c1] - s[r1, c0] + s[r0, c0])

    def _count_oriented(self, rect: OrientedRect) -> int:
        box = rect.bounds
        idx = self._index_range(box)
        if idx is None or self.count(box) == 0:
            return 0  # the summed-area table answers most footprints without touching the cells
        r0, r1, c0, c1 = idx
        k = self.cell_m
        # each cell as the part of it inside the field (the last row and column may reach past it)
        x0 = np.arange(c0, c1) * k
        x1 = np.minimum(x0 + k, self.width_m)
        y1 = self.height_m - np.arange(r0, r1) * k
        y0 = np.maximum(y1 - k, 0.0)
        cx, hx = 0.5 * (x0 + x1)[None, :], 0.5 * (x1 - x0)[None, :]
        cy, hy = 0.5 * (y0 + y1)[:, None], 0.5 * (y1 - y0)[:, None]
        # separating axes: x and y are the bounding box's (already overlapping), u and v the rectangle's
        # own, along which a cell reaches hx |a_x| + hy |a_y| from its centre
        u, v = rect.to_local(cx, cy)
        (ux, uy), (vx, vy) = rect.axes
        hit = (np.abs(u) < 0.5 * rect.width + hx * abs(ux) + hy * abs(uy)) \
            & (np.abs(v) < 0.5 * rect.height + hx * abs(vx) + hy * abs(vy)) \
            & (cx + hx > box.x0) & (cx - hx < box.x1) & (cy + hy > box.y0) & (cy - hy < box.y1)
        return int(np.count_nonzero(hit & self.cells[r0:r1, c0:c1]))

    def extreme_corners(self) -> np.ndarray:
        """N x 2 world corners of the first and last data cell of every row (clipped to the field):
        their convex hull is the data's, from 8 points a row instead of 4 a cell."""
        rows = np.flatnonzero(self.cells.any(axis=1))
        if not len(rows):
            return np.zeros((0, 2))
        sub = self.cells[rows]
        first = sub.argmax(axis=1)
        last = sub.shape[1] - 1 - sub[:, ::-1].argmax(axis=1)
        k = self.cell_m
        top = np.minimum(self.height_m, self.height_m - rows * k)
        bottom = np.maximum(0.0, self.height_m - (rows + 1) * k)
        left = first * k
        right = np.minimum(self.width_m, (last + 1) * k)
        xs = np.stack([left, left, right, right], axis=1)
        ys = np.stack([top, bottom, top, bottom], axis=1)
        return np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64)

    def any(self, rect: Rect | OrientedRect) -> bool:
        """Whether any ground with data lies under the rectangle."""
        return self.count(rect) > 0

    @property
    def bounds(self) -> Rect | None:
        """Bounding rectangle of the data (None when there is none)."""
        rows = np.flatnonzero(self.cells.any(axis=1))
        cols = np.flatnonzero(self.cells.any(axis=0))
        if not len(rows):
            return None
        return Rect(float(cols[0] * self.cell_m), float(max(0.0, self.height_m - (rows[-1] + 1) * self.cell_m)),
                    float(min(self.width_m, (cols[-1] + 1) * self.cell_m)), float(self.height_m - rows[0] * self.cell_m))


def points_in_polygon(x: np.ndarray, y: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd test of points (broadcast x, y) against a closed polygon of (x, y) vertices."""
    inside = np.zeros(np.broadcast(x, y).shape, dtype=bool)
    n = len(poly)
    for i in range(n):
        xa, ya = poly[i]
        xb, yb = poly[(i + 1) % n]
        if ya == yb:
            continue
        crosses = (ya > y) != (yb > y)
        x_at = xa + (y - ya) * (xb - xa) / (yb - ya)
        inside ^= crosses & (x < x_at)
    return inside
