"""What a set of images says about one ground rectangle: its semantic ratio and accuracy.

The rectangle is a Rect (north-up footprints) or an OrientedRect (a footprint flown at a yaw,
sim.core.geometry); both clip to the field with intersection() and select pixels with inside().

A descent's sub-lawnmower footprints may reach past the parent footprint; only pixels whose
ground point lies inside the parent rectangle count, so sigma at h' and sigma at h_max describe
the same ground.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from perception.field_map import FieldMap
from perception.metrics import SegmentationScores, confusion_matrix, scores_from_confusion
from sim.core.capture import Capture, pixels_inside
from sim.core.classes import CLASSES_OF_INTEREST, CROP, WEED
from sim.core.field import Field
from sim.core.geometry import OrientedRect, Rect
from sim.core.summary import RegionSummary


@dataclass(frozen=True)
class RegionObservation:
    """What the predictions say about a rectangle (predicted class shares, the network's mean
    uncertainty) and, with ground truth, its confusion matrix."""

    sigma: float
    pixels: int
    confusion: np.ndarray
    crop: float = 0.0
    weed: float = 0.0
    uncertainty: float = 0.0

    @property
    def miou(self) -> float:
        return scores_from_confusion(self.confusion).miou

    @property
    def summary(self) -> RegionSummary:
        return RegionSummary(crop=self.crop, weed=self.weed, uncertainty=self.uncertainty)


def observe_region(
    captures: Sequence[Capture],
    predictions: Sequence[np.ndarray],
    field: Field,
    rect: Rect | OrientedRect,
    confidences: Sequence[np.ndarray] | None = None,
    classes: Sequence[int] = CLASSES_OF_INTEREST,
    num_classes: int = 3,
) -> RegionObservation:
    """Pool the images' pixels that fall inside `rect` and the field: the predicted class shares
    (sigma, crop, weed), the mean uncertainty when the network's confidences are given, and the
    confusion against the truth.

    The inside mask is geometric (rect clipped to the field's extent), never taken from the
    ground truth, so the same function serves the mission, where the shares must not see labels.
    """
    clipped = rect.intersection(field.rect)
    if clipped is None:
        raise ValueError(f"region {rect} lies outside the field {field.name!r}")
    if len(captures) != len(predictions) or not captures:
        raise ValueError(f"need one prediction per capture (got {len(captures)} captures, {len(predictions)} predictions)")
    counts = np.zeros(256, dtype=np.int64)
    margin_sum = 0
    conf = np.zeros((num_classes, num_classes + 1), dtype=np.int64)
    for i, (cap, pred) in enumerate(zip(captures, predictions)):
        inside = pixels_inside(cap, field, clipped)
        sel = pred[inside]
        counts += np.bincount(sel, minlength=256)
        if confidences is not None:
            margin_sum += int(confidences[i][inside].sum(dtype=np.int64))
        conf += confusion_matrix(cap.labels[inside], sel, num_classes)
    total = int(counts.sum())
    if not total:
        return RegionObservation(sigma=0.0, pixels=0, confusion=conf)
    crop, weed = counts[CROP] / total, counts[WEED] / total
    uncertainty = 1.0 - margin_sum / (255.0 * total) if confidences is not None else 0.0
    return RegionObservation(sigma=float(counts[list(classes)].sum() / total), pixels=total, confusion=conf,
                             crop=float(crop), weed=float(weed), uncertainty=float(uncertainty))


def region_summary(capture: Capture, prediction: np.ndarray, confidence: np.ndarray | None, field: Field,
                   rect: Rect | OrientedRect) -> RegionSummary:
    """The summary of one image over `rect`: what observe_region gives, without the confusion matrix."""
    clipped = rect.intersection(field.rect)
    if clipped is None:
        raise ValueError(f"region {rect} lies outside the field {field.name!r}")
    inside = pixels_inside(capture, field, clipped)
    sel = prediction[inside]
    if not sel.size:
        return RegionSummary(0.0, 0.0, 0.0)
    counts = np.bincount(sel, minlength=256)
    uncertainty = 1.0 - float(confidence[inside].mean()) / 255.0 if confidence is not None else 0.0
    return RegionSummary(crop=float(counts[CROP] / sel.size), weed=float(counts[WEED] / sel.size),
                         uncertainty=uncertainty)


def map_scores_in(field_map: FieldMap, field: Field, rect: Rect) -> SegmentationScores:
    """Scores of the fused map over the cells whose centres lie inside `rect` (world metres).

    Used to report accuracy on a held-out part of a field (e.g. the part of potato-north the
    network never saw in training) beside the whole-field score.
    """
    k = field_map.cell_px
    gh, gw = field_map.shape
    cols = (np.arange(gw) + 0.5) * k * field.gsd_m
    rows_y = field.height_m - (np.arange(gh) + 0.5) * k * field.gsd_m
    c_sel = (cols >= rect.x0) & (cols < rect.x1)
    r_sel = (rows_y >= rect.y0) & (rows_y < rect.y1)
    if not c_sel.any() or not r_sel.any():
        raise ValueError(f"evaluation region {rect} contains no map cell of field {field.name!r}")
    truth = field_map.truth_of(field)[np.ix_(r_sel, c_sel)]
    pred = field_map.labels[np.ix_(r_sel, c_sel)]
    return scores_from_confusion(confusion_matrix(truth, pred))
