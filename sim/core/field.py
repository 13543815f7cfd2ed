"""A field: RGB orthomosaic, label raster and ground sampling distance.

Field pixel coordinates are continuous, like image pixels: (u, v) with the centre of pixel
(col, row) at (col + 0.5, row + 0.5).  The field occupies the world rectangle
[0, width_m] x [0, height_m] on the ground plane, north up: row 0 is the north edge (y = height_m).
"""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field as dataclass_field
from functools import cached_property

import numpy as np

from sim.core.classes import CLASS_NAMES, IGNORE
from sim.core.datamask import DataMask
from sim.core.geometry import Rect
from sim.core.io import array_digest
from sim.core.window import RasterWindow, read_window

RGB_BANDS: tuple[str, ...] = ("red", "green", "blue")
"""What the three image channels hold, in order."""
CIR_BANDS: tuple[str, ...] = ("nir", "red", "green")
"""A colour-infrared composite, as the WeedMap RedEdge orthomosaics store it."""


@dataclass(frozen=True, eq=False)
class Field:
    """An orthomosaic with pixel-aligned labels (0 soil, 1 crop, 2 weed, 255 ignore)."""

    name: str
    rgb: np.ndarray
    labels: np.ndarray
    gsd_m: float
    classes: dict = dataclass_field(default_factory=lambda: dict(CLASS_NAMES))
    source: str = ""
    license: str = ""
    bands: tuple[str, ...] = RGB_BANDS
    boundary_m: np.ndarray | None = None  # optional field polygon (x, y) in world metres
    rgb_digest: str | None = None  # the digest of rgb, when a cache entry recorded it (else computed)

    @cached_property
    def data_mask(self) -> DataMask:
        """Where the field has data: inside boundary_m when given, else where labels are not IGNORE."""
        if self.boundary_m is not None:
            return DataMask.from_polygon(self.boundary_m, self.width_m, self.height_m)
        if self.labels.max(initial=0) != IGNORE:  # IGNORE is uint8's maximum: a max is 10x cheaper than ==
            return DataMask.everywhere(self.width_m, self.height_m)
        return DataMask.from_labels(self.labels, self.gsd_m, IGNORE)

    def __post_init__(self) -> None:
        if self.rgb.ndim != 3 or self.rgb.shape[2] != 3 or self.rgb.dtype != np.uint8:
            raise ValueError(f"field {self.name!r}: rgb must be H x W x 3 uint8, got {self.rgb.shape} {self.rgb.dtype}")
        if self.labels.shape != self.rgb.shape[:2] or self.labels.dtype != np.uint8:
            raise ValueError(
                f"field {self.name!r}: labels must be uint8 of the RGB size {self.rgb.shape[:2]}, "
                f"got {self.labels.shape} {self.labels.dtype}"
            )
        if len(self.bands) != 3 or not all(isinstance(b, str) and b for b in self.bands):
            raise ValueError(f"field {self.name!r}: bands must be 3 channel names, got {self.bands!r}")
        if not (self.gsd_m > 0):
            raise ValueError(f"field {self.name!r}: gsd_m must be > 0 m/px, got {self.gsd_m!r}")

    @property
    def width_px(self) -> int:
        return int(self.rgb.shape[1])

    @property
    def height_px(self) -> int:
        return int(self.rgb.shape[0])

    @cached_property
    def digest(self) -> str:
        """Content hash of the image raster, computed once (keys texture and initialisation caches)."""
        return self.rgb_digest or array_digest(self.rgb)

    @property
    def rect(self) -> Rect:
        """The field's extent on the ground, [0, width_m] x [0, height_m]."""
        return Rect(0.0, 0.0, self.width_m, self.height_m)

    @property
    def width_m(self) -> float:
        return self.width_px * self.gsd_m

    @property
    def height_m(self) -> float:
        return self.height_px * self.gsd_m

    def window(self, rect: Rect, gsd_m: float | None = None) -> RasterWindow:
        """The rasters inside the world rectangle `rect` at gsd_m (a whole multiple of the field's,
        default the field's own), read from the arrays (see sim.core.window)."""
        return read_window(self._read, self.rgb.shape[:2], self.gsd_m, rect, self.gsd_m if gsd_m is None else gsd_m)

    def _read(self, r0: int, r1: int, c0: int, c1: int) -> tuple[np.ndarray, np.ndarray]:
        return self.rgb[r0:r1, c0:c1], self.labels[r0:r1, c0:c1]

    def world_to_pixel_matrix(self) -> np.ndarray:
        """3x3 affine map from world ground (x, y, 1) to field pixels (u, v, 1)."""
        s = 1.0 / self.gsd_m
        return np.array([[s, 0.0, 0.0], [0.0, -s, self.height_px], [0.0, 0.0, 1.0]])

    def pixel_to_world_matrix(self) -> np.ndarray:
        """3x3 affine map from field pixels (u, v, 1) to world ground (x, y, 1)."""
        return np.array([[self.gsd_m, 0.0, 0.0], [0.0, -self.gsd_m, self.height_m], [0.0, 0.0, 1.0]])

    def world_to_pixel(self, x: float, y: float) -> tuple[float, float]:
        return x / self.gsd_m, self.height_px - y / self.gsd_m

    def pixel_to_world(self, u: float, v: float) -> tuple[float, float]:
        return u * self.gsd_m, (self.height_px - v) * self.gsd_m
