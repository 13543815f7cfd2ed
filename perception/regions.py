"""What a set of images says about one ground rectangle: its semantic ratio and accuracy.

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
from sim.core.classes import CLASSES_OF_INTEREST
from sim.core.field import Field
from sim.core.geometry import Rect


@dataclass(frozen=True)
class RegionObservation:
    """Vegetation ratio of the predictions over a rectangle and, with ground truth, its confusion matrix."""

    sigma: float
    pixels: int
    confusion: np.ndarray

    @property
    def miou(self) -> float:
        return scores_from_confusion(self.confusion).miou


def observe_region(
    captures: Sequence[Capture],
    predictions: Sequence[np.ndarray],
    field: Field,
    rect: Rect,
    classes: Sequence[int] = CLASSES_OF_INTEREST,
    num_classes: int = 3,
) -> RegionObservation:
    """Pool the images' pixels that fall inside `rect` and the field: sigma of the predictions, confusion vs truth.

    The inside mask is geometric (rect clipped to the field's extent), never taken from the
    ground truth, so the same function serves the mission, where sigma must not see labels.
    """
    clipped = rect.intersection(field.rect)
    if clipped is None:
        raise ValueError(f"region {rect} lies outside the field {field.name!r}")
    if len(captures) != len(predictions) or not captures:
        raise ValueError(f"need one prediction per capture (got {len(captures)} captures, {len(predictions)} predictions)")
    interest = 0
    total = 0
    conf = np.zeros((num_classes, num_classes + 1), dtype=np.int64)
    for cap, pred in zip(captures, predictions):
        inside = pixels_inside(cap, field, clipped)
        sel = pred[inside]
        total += int(sel.size)
        interest += int(np.isin(sel, classes).sum())
        conf += confusion_matrix(cap.labels[inside], sel, num_classes)
    sigma = interest / total if total else 0.0
    return RegionObservation(sigma=float(sigma), pixels=total, confusion=conf)


def region_sigma(capture: Capture, prediction: np.ndarray, field: Field, rect: Rect,
                 classes: Sequence[int] = CLASSES_OF_INTEREST) -> float:
    """sigma of one image over `rect`: what observe_region gives, without the confusion matrix."""
    clipped = rect.intersection(field.rect)
    if clipped is None:
        raise ValueError(f"region {rect} lies outside the field {field.name!r}")
    sel = prediction[pixels_inside(capture, field, clipped)]
    if not sel.size:
        return 0.0
    counts = np.bincount(sel, minlength=256)
    return float(counts[list(classes)].sum() / sel.size)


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
    truth = field_map.ground_truth(field.labels)[np.ix_(r_sel, c_sel)]
    pred = field_map.labels[np.ix_(r_sel, c_sel)]
    return scores_from_confusion(confusion_matrix(truth, pred))
