"""A read-only window of a field's rasters: a world rectangle at a resolution, from any pixel source.

Why: a farm field (sim.world.farm) is too large to hold whole, so every stage that reads the
ground (textures, labels, overviews) asks for the part it needs, `field.window(rect, gsd_m)`,
and a plain Field answers the same call from its arrays ("real fields stay real, through the
same tiles").

The window is snapped outwards to whole blocks of k = gsd_m / field gsd field pixels, the block
grid anchored at field pixel (0, 0) (the north-west corner), so that windows of the same
resolution agree texel for texel where they overlap, and a window at 2**L field pixels is
exactly the LOD level L of the tiles in sim.world.ground.  The image is the block mean
(as cv2.INTER_AREA rounds it, in numpy: sim.core imports nothing but numpy), labels the block's centre pixel (field_map's ground-truth sampling).
Outside the field the image repeats the edge pixels (as the ground textures' padding does) and
labels are IGNORE.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sim.core.classes import IGNORE
from sim.core.geometry import Rect

Read = Callable[[int, int, int, int], tuple[np.ndarray, np.ndarray]]
"""read(r0, r1, c0, c1) -> (rgb, labels) of field pixels [r0, r1) x [c0, c1), all inside the field."""

MAX_WINDOW_READ_PX = 200_000_000  # field pixels one window may read (a guard against reading a farm whole)
_SNAP_TOL = 1e-6  # a rectangle edge within this many pixels of a block edge is on it (float metres)


@dataclass(frozen=True, eq=False)
class RasterWindow:
    """Field pixels [r0, r0 + k * h) x [c0, c0 + k * w) at k field pixels per window pixel.

    rgb: h x w x 3 uint8; labels: h x w uint8; rect: the world rectangle covered (the request
    snapped outwards); gsd_m: metres per window pixel.
    """

    rgb: np.ndarray
    labels: np.ndarray
    rect: Rect
    gsd_m: float
    r0: int
    c0: int
    step: int

    def field_to_window_matrix(self) -> np.ndarray:
        """3x3 affine map from field pixels (u, v, 1) to window pixels (both continuous, centres at +0.5)."""
        s = 1.0 / self.step
        return np.array([[s, 0.0, -self.c0 * s], [0.0, s, -self.r0 * s], [0.0, 0.0, 1.0]])


def window_step(gsd_m: float, field_gsd_m: float) -> int:
    """Field pixels per window pixel; gsd_m must be a whole multiple of the field's GSD."""
    if not (gsd_m > 0 and math.isfinite(gsd_m)):
        raise ValueError(f"window gsd_m must be a finite number > 0 m/px, got {gsd_m!r}")
    k = gsd_m / field_gsd_m
    step = round(k)
    if step < 1 or abs(k - step) > 1e-6 * max(1.0, k):
        raise ValueError(f"window gsd_m {gsd_m!r} must be a whole multiple (>= 1) of the field's {field_gsd_m!r} m/px")
    return step


def snap_window(rect: Rect, field_height_px: int, field_gsd_m: float, step: int) -> tuple[int, int, int, int]:
    """(r0, r1, c0, c1) field pixels of `rect` snapped outwards to blocks of `step` px (see module notes)."""
    if rect.width <= 0 or rect.height <= 0:
        raise ValueError(f"window rect must have an area, got {rect}")
    u0, u1 = rect.x0 / field_gsd_m, rect.x1 / field_gsd_m
    v0, v1 = field_height_px - rect.y1 / field_gsd_m, field_height_px - rect.y0 / field_gsd_m
    c0 = step * math.floor(u0 / step + _SNAP_TOL)
    c1 = step * math.ceil(u1 / step - _SNAP_TOL)
    r0 = step * math.floor(v0 / step + _SNAP_TOL)
    r1 = step * math.ceil(v1 / step - _SNAP_TOL)
    return r0, max(r1, r0 + step), c0, max(c1, c0 + step)


def pixels_rect(r0: int, r1: int, c0: int, c1: int, field_height_px: int, field_gsd_m: float) -> Rect:
    """The world rectangle of field pixels [r0, r1) x [c0, c1) (field row 0 is the north edge)."""
    g = field_gsd_m
    return Rect(c0 * g, (field_height_px - r1) * g, c1 * g, (field_height_px - r0) * g)


def _clamped(a: int, b: int, n: int) -> tuple[int, int]:
    """The part of [a, b) inside [0, n), or the nearest edge pixel when they do not meet."""
    lo = min(max(a, 0), n - 1)
    hi = max(min(b, n), lo + 1)
    return lo, hi


def read_window(read: Read, shape: tuple[int, int], field_gsd_m: float, rect: Rect, gsd_m: float) -> RasterWindow:
    """The window of `rect` at gsd_m of a field of `shape` (rows, cols) whose pixels `read` returns."""
    h, w = int(shape[0]), int(shape[1])
    step = window_step(gsd_m, field_gsd_m)
    r0, r1, c0, c1 = snap_window(rect, h, field_gsd_m, step)
    if (r1 - r0) * (c1 - c0) > MAX_WINDOW_READ_PX:
        raise ValueError(f"window {rect} reads {(r1 - r0) * (c1 - c0):,} field px, above the limit of "
                         f"{MAX_WINDOW_READ_PX:,}; ask for less, or for a coarser overview")
    ra, rb = _clamped(r0, r1, h)
    ca, cb = _clamped(c0, c1, w)
    rgb, lab = read(ra, rb, ca, cb)
    rgb, lab = np.asarray(rgb), np.asarray(lab)
    if (ra, rb, ca, cb) != (r0, r1, c0, c1):
        if r0 <= ra and rb <= r1 and c0 <= ca and cb <= c1:  # the window holds the field part it read: pad it
            top, bottom, left, right = ra - r0, r1 - rb, ca - c0, c1 - cb
            rgb = np.pad(rgb, ((top, bottom), (left, right), (0, 0)), mode="edge")
            lab = np.pad(lab, ((top, bottom), (left, right)), mode="constant", constant_values=IGNORE)
        else:  # no overlap on an axis: the nearest edge pixel, repeated
            rows = np.clip(np.arange(r0, r1), ra, rb - 1) - ra
            cols = np.clip(np.arange(c0, c1), ca, cb - 1) - ca
            rgb = rgb[rows][:, cols]
            lab = np.full((r1 - r0, c1 - c0), IGNORE, np.uint8)
    if step > 1:
        rgb = block_mean(rgb, step)
        lab = centre_sample(lab, step)  # the window is whole blocks: every block's centre pixel
    return RasterWindow(rgb=np.ascontiguousarray(rgb), labels=np.ascontiguousarray(lab),
                        rect=pixels_rect(r0, r1, c0, c1, h, field_gsd_m),
                        gsd_m=step * field_gsd_m, r0=r0, c0=c0, step=step)


def block_mean(rgb: np.ndarray, step: int) -> np.ndarray:
    """The mean of every whole step x step block of an H x W x C uint8 image, rounded as
    cv2.resize(INTER_AREA) rounds an integer downscale (2: half up; larger: to nearest even)."""
    h, w = rgb.shape[0] // step, rgb.shape[1] // step
    sums = rgb[:h * step, :w * step].reshape(h, step, w, step, -1).sum(axis=(1, 3), dtype=np.int64)
    if step == 2:
        out = (sums + 2) >> 2
    else:
        out = np.rint(sums.astype(np.float32) * np.float32(1.0 / (step * step)))
    return np.clip(out, 0, 255).astype(np.uint8)


def centre_sample(labels: np.ndarray, step: int) -> np.ndarray:
    """The label at the centre pixel of every whole step x step cell of an H x W array
    ((H // step) x (W // step), partial cells at the east and south edges dropped); a view."""
    gh, gw = labels.shape[0] // step, labels.shape[1] // step
    return labels[step // 2: gh * step: step, step // 2: gw * step: step]


def centre_labels(field, step: int) -> np.ndarray:
    """The field's label at the centre pixel of every whole step x step cell ((H // step) x
    (W // step), partial cells at the east and south edges dropped): the ground truth of a map
    with cells of `step` pixels (perception.field_map).  A tiled field (one with label_blocks) is
    read tile by tile, so only the result is ever whole."""
    if int(step) != step or step < 1:
        raise ValueError(f"step must be a positive integer, got {step!r}")
    step = int(step)
    gh, gw = field.height_px // step, field.width_px // step
    blocks = getattr(field, "label_blocks", None)
    if not callable(blocks):
        return np.ascontiguousarray(centre_sample(np.asarray(field.labels), step))
    out = np.full((gh, gw), IGNORE, np.uint8)
    for r0, c0, lab in blocks():
        h, w = lab.shape
        # cells whose centre pixel (i * step + step // 2) lies in this block's rows / columns
        i0, i1 = max(0, -(-(r0 - step // 2) // step)), min(gh, (r0 + h - 1 - step // 2) // step + 1)
        j0, j1 = max(0, -(-(c0 - step // 2) // step)), min(gw, (c0 + w - 1 - step // 2) // step + 1)
        if i1 > i0 and j1 > j0:
            out[i0:i1, j0:j1] = lab[i0 * step + step // 2 - r0: (i1 - 1) * step + step // 2 - r0 + 1: step,
                                    j0 * step + step // 2 - c0: (j1 - 1) * step + step // 2 - c0 + 1: step]
    return out
