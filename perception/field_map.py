"""The fused field map: every segmented image projected onto a label raster over the field.

Grid: cells of `cell_px` x `cell_px` field pixels (cell_px = 1: the field's own resolution).
Cell (col, row) covers field pixels [col*k, (col+1)*k) x [row*k, (row+1)*k); partial cells at
the east / south edges (when the field size is not a multiple of k) are dropped.  The ground
truth on a coarser grid is the field label at each cell's centre pixel (nearest neighbour),
so it stays pixel-exact and never blends classes.

Each cell keeps the label of the highest-resolution observation (lowest GSD) that covered its
centre; among equal GSDs the latest observation wins. With a BayesFusion (perception.fusion) the
cell keeps a class posterior instead, every observation adding its evidence, and shows its most
probable class.  Cells never observed hold UNOBSERVED,
which perception.metrics scores as a class that never matches (wrong for every class).

With the field's ground truth attached (for_field), the map keeps its confusion matrix against
it up to date as images are fused (each update counts only the cells it changes), so scoring the
map at any moment (the mission's objective after every step) costs nothing like re-scoring the
whole field; `confusion_` equals confusion() recomputed from scratch, count for count.

Projection: through Capture.image_to_field (image pixels -> field pixels, continuous
convention, pixel (c, r) centred at (c+0.5, r+0.5)).  Each observation is warped with
cv2.warpAffine (nearest) into the bounding box of its footprint only, never over the field.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from perception.fusion import NUM_CLASSES, BayesFusion
from perception.metrics import SegmentationScores, confusion_matrix, scores_from_confusion
from sim.core.classes import IGNORE, UNOBSERVED, label_thumbnail
from sim.core.field import Field
from sim.core.window import centre_labels, centre_sample

_OUTSIDE = 255  # border value of the warp: cell centre outside the image


def translation(dx: float, dy: float) -> np.ndarray:
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


def cell_from_image(image_to_field: np.ndarray, cell_px: int) -> np.ndarray:
    """3x3 map from image pixels to continuous cell coordinates (cell = cell_px field pixels)."""
    h = np.asarray(image_to_field, dtype=np.float64)
    if h.shape != (3, 3):
        raise ValueError(f"image_to_field must be 3 x 3, got {h.shape}")
    return np.diag([1.0 / cell_px, 1.0 / cell_px, 1.0]) @ h


def footprint_bbox(
    image_to_cell: np.ndarray, image_w: int, image_h: int, grid_w: int, grid_h: int
) -> tuple[int, int, int, int] | None:
    """Integer cell box [x0, x1) x [y0, y1) holding the image footprint, clipped to the grid; None if empty."""
    corners = np.array([[0, 0, 1], [image_w, 0, 1], [image_w, image_h, 1], [0, image_h, 1]], dtype=np.float64)
    pts = corners @ image_to_cell.T
    pts = pts[:, :2] / pts[:, 2:3]
    x0 = max(0, int(math.floor(pts[:, 0].min())))
    y0 = max(0, int(math.floor(pts[:, 1].min())))
    x1 = min(grid_w, int(math.ceil(pts[:, 0].max())))
    y1 = min(grid_h, int(math.ceil(pts[:, 1].max())))
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1


def warp_labels_to_cells(
    labels: np.ndarray, image_to_cell: np.ndarray, box: tuple[int, int, int, int]
) -> np.ndarray:
    """Image labels sampled (nearest) at the centres of the cells in `box`; 255 where the centre is outside the image.

    cv2 puts pixel centres at integer coordinates, we at +0.5: cell index x in the box is the
    continuous cell point (x0 + x + 0.5), whose image point u maps to cv2's u - 0.5.
    """
    x0, y0, x1, y1 = box
    cell_to_image = np.linalg.inv(image_to_cell)
    m = translation(-0.5, -0.5) @ cell_to_image @ translation(x0 + 0.5, y0 + 0.5)
    return cv2.warpAffine(
        np.ascontiguousarray(labels),
        m[:2],
        (x1 - x0, y1 - y0),
        flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=_OUTSIDE,
    )


RESOLUTION_TOLERANCE = 0.05
"""Two images whose GSDs lie within 5 % of one flown level have the same resolution (see resolution)."""


def resolution(gsd_m: float, levels_m: tuple[float, ...] | None) -> np.float32:
    """The resolution an image is fused at: the GSD of the level it was flown for when it is within
    RESOLUTION_TOLERANCE of one, else its own. A flown capture sits a few cm off its waypoint's
    altitude, so without this the 'finest wins' rule would rank two images of one level by that
    scatter; with it they tie and the latest wins, as the rule intends."""
    if levels_m:
        nearest = min(levels_m, key=lambda g: abs(g - gsd_m))
        if abs(gsd_m - nearest) <= RESOLUTION_TOLERANCE * nearest:
            return np.float32(nearest)
    return np.float32(gsd_m)


def grid_index(shape: tuple[int, int], grid_shape: tuple[int, int]) -> np.ndarray:
    """Per map cell, the index of its cell in a coarse grid_shape grid (row-major)."""
    gh, gw = shape
    rows = (np.arange(gh) * grid_shape[0] // gh).astype(np.int64)
    cols = (np.arange(gw) * grid_shape[1] // gw).astype(np.int64)
    return rows[:, None] * grid_shape[1] + cols[None, :]


class FieldMap:
    """Label raster over the field fused from segmented images, best (lowest) GSD per cell."""

    def __init__(self, field_height_px: int, field_width_px: int, cell_px: int = 1,
                 fusion: BayesFusion | None = None, levels_m: tuple[float, ...] | None = None) -> None:
        if int(cell_px) != cell_px or cell_px < 1:
            raise ValueError(f"cell_px must be a positive integer, got {cell_px!r}")
        if field_height_px < cell_px or field_width_px < cell_px:
            raise ValueError(f"field of {field_width_px} x {field_height_px} px is smaller than one cell of {cell_px} px")
        self.cell_px = int(cell_px)
        self.field_shape = (int(field_height_px), int(field_width_px))
        gh, gw = field_height_px // self.cell_px, field_width_px // self.cell_px
        self.labels = np.full((gh, gw), UNOBSERVED, dtype=np.uint8)
        self.fusion = fusion
        self.levels_m = tuple(levels_m) if levels_m else None  # the flown levels' GSDs (resolution)
        if fusion is None:  # the paper's rule: the finest image's label
            self.best_gsd = np.full((gh, gw), np.inf, dtype=np.float32)
        else:  # Bayesian: a log class posterior per cell, uniform before any image
            self.log_posterior = np.zeros((gh, gw, NUM_CLASSES), dtype=np.float32)
        self.observations = 0
        self.labelled: np.ndarray | None = None  # cells with ground truth (set by for_field)
        self.truth: np.ndarray | None = None  # the ground truth on this grid (set by for_field)
        self.confusion_: np.ndarray | None = None  # running confusion against truth (with truth)
        self.observed_labelled_ = 0  # labelled cells some image has seen (with truth)

    @classmethod
    def for_field(cls, field: Field, cell_m: float | None = None, fusion: BayesFusion | None = None,
                  levels_m: tuple[float, ...] | None = None) -> "FieldMap":
        """A map over `field`; cell_m (metres) rounds to a whole number of field pixels (None: the field's
        own); fusion: Bayesian fusion with these likelihoods (None: the finest image's label);
        levels_m: the GSDs the mission flies (images at one level then tie: resolution)."""
        if cell_m is None:
            k = 1
        else:
            if not (cell_m > 0):
                raise ValueError(f"cell_m must be > 0 m, got {cell_m!r}")
            k = max(1, int(round(cell_m / field.gsd_m)))
        fmap = cls(field.height_px, field.width_px, k, fusion, levels_m)
        fmap.attach_truth(centre_labels(field, k))  # = ground_truth(field.labels), read tile by tile for a tiled field
        return fmap

    def attach_truth(self, truth: np.ndarray) -> None:
        """Score the map against `truth` (this grid's ground truth) from now on, incrementally."""
        if truth.shape != self.shape:
            raise ValueError(f"ground truth of shape {truth.shape} does not fit the map's grid {self.shape}")
        self.truth = truth
        self.labelled = truth != IGNORE
        self.confusion_ = confusion_matrix(truth, self.labels)
        self.observed_labelled_ = int(np.count_nonzero(self.labelled & (self.labels != UNOBSERVED)))

    @property
    def shape(self) -> tuple[int, int]:
        return self.labels.shape  # type: ignore[return-value]

    def add(self, labels: np.ndarray, image_to_field: np.ndarray, gsd_m: float) -> int:
        """Fuse one segmented image; returns the number of cells it updated."""
        labels = np.asarray(labels)
        if labels.ndim != 2 or labels.dtype != np.uint8:
            raise ValueError(f"labels must be H x W uint8, got {labels.shape} {labels.dtype}")
        if labels.size and labels.max() >= UNOBSERVED:
            raise ValueError(f"labels must be classes < {UNOBSERVED}, got max {int(labels.max())}")
        if not (gsd_m > 0):
            raise ValueError(f"gsd_m must be > 0, got {gsd_m!r}")
        a = cell_from_image(image_to_field, self.cell_px)
        box = footprint_bbox(a, labels.shape[1], labels.shape[0], self.shape[1], self.shape[0])
        if box is None:
            return 0
        x0, y0, x1, y1 = box
        obs = warp_labels_to_cells(labels, a, box)
        labels = self.labels[y0:y1, x0:x1]
        if self.fusion is None:
            best = self.best_gsd[y0:y1, x0:x1]
            res = resolution(gsd_m, self.levels_m)
            update = (obs != _OUTSIDE) & (res <= best)
            best[update] = res
            new = obs[update]
        else:
            seen = obs != _OUTSIDE
            posterior = self.log_posterior[y0:y1, x0:x1]
            posterior[seen] += self.fusion.evidence(obs[seen], gsd_m)
            update = seen
            new = posterior[seen].argmax(axis=1).astype(np.uint8)
        if self.truth is not None:
            truth = self.truth[y0:y1, x0:x1][update]
            old = labels[update]
            self.confusion_ += confusion_matrix(truth, new) - confusion_matrix(truth, old)
            self.observed_labelled_ += int(np.count_nonzero((old == UNOBSERVED) & (truth != IGNORE)))
        labels[update] = new
        self.observations += 1
        return int(update.sum())

    def add_capture(self, capture, labels: np.ndarray) -> int:
        """Fuse the segmentation `labels` of a sim.core.capture.Capture."""
        return self.add(labels, capture.image_to_field, capture.gsd_m)

    def truth_of(self, field) -> np.ndarray:
        """The ground truth on this grid: the attached one, else computed from the field's labels."""
        return self.truth if self.truth is not None else centre_labels(field, self.cell_px)

    def ground_truth(self, field_labels: np.ndarray) -> np.ndarray:
        """Field ground truth on this map's grid (label at each cell's centre pixel)."""
        field_labels = np.asarray(field_labels)
        if field_labels.shape != self.field_shape:
            raise ValueError(f"field labels shape {field_labels.shape} != map's field shape {self.field_shape}")
        return centre_sample(field_labels, self.cell_px)

    def observed_fraction(self) -> float:
        """Share of the cells with ground truth (all cells without it) that some image has seen
        (kept up to date as images are fused: the video asks at every capture)."""
        if self.labelled is None:
            return float((self.labels != UNOBSERVED).mean())
        if self.confusion_ is None:  # cells marked labelled without ground truth: count them
            seen = self.labels != UNOBSERVED
            n = np.count_nonzero(self.labelled)
            return np.count_nonzero(np.logical_and(seen, self.labelled, out=seen)) / n if n else 0.0
        n = int(self.confusion_.sum())
        return self.observed_labelled_ / n if n else 0.0

    def grid_counts(self, grid_shape: tuple[int, int]) -> np.ndarray:
        """Per cell of a coarse grid (row-major), its labelled cells by what the map shows: soil,
        crop, weed, unobserved (a summary for a learned planner; counted from scratch)."""
        if self.labelled is None:
            raise ValueError("the map has no ground truth attached: it cannot tell labelled cells")
        shown = np.minimum(self.labels[self.labelled], NUM_CLASSES).astype(np.int64)  # UNOBSERVED -> 3
        cells = grid_index(self.shape, grid_shape)[self.labelled]
        g = int(np.prod(grid_shape))
        return np.bincount(cells * (NUM_CLASSES + 1) + shown, minlength=g * (NUM_CLASSES + 1)).reshape(g, NUM_CLASSES + 1)

    def scores(self) -> SegmentationScores:
        """The map's scores against its attached ground truth now (unobserved cells count as wrong)."""
        if self.confusion_ is None:
            raise ValueError("the map has no ground truth attached (FieldMap.for_field attaches it)")
        return scores_from_confusion(self.confusion_)

    def display_thumbnail(self, max_width: int, max_height: int) -> tuple[np.ndarray, int]:
        """(thumbnail, stride): label_thumbnail of display_labels(), without its full-size temporary
        (the display labels of the sampled cells only)."""
        thumb, step = label_thumbnail(self.labels, max_width, max_height)
        if self.labelled is None:
            return thumb, step
        return np.where(self.labelled[step // 2::step, step // 2::step], thumb, np.uint8(IGNORE)), step

    def display_labels(self) -> np.ndarray:
        """The map for showing: cells without ground truth (no data) as IGNORE, never-seen as UNOBSERVED."""
        if self.labelled is None:
            return self.labels
        return np.where(self.labelled, self.labels, np.uint8(IGNORE))

    def confusion(self, field_labels: np.ndarray, num_classes: int = 3) -> np.ndarray:
        return confusion_matrix(self.ground_truth(field_labels), self.labels, num_classes)

    def evaluate(self, field_labels: np.ndarray, num_classes: int = 3) -> SegmentationScores:
        """Field mIoU against the ground truth; unobserved cells count as wrong."""
        return scores_from_confusion(self.confusion(field_labels, num_classes))
