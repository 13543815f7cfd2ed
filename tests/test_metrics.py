"""Metrics against hand-computed values."""
from __future__ import annotations

import math

import numpy as np
import pytest

from perception.metrics import (
    confusion_matrix,
    evaluate,
    iou_per_class,
    mean_iou,
    semantic_ratio,
)
from sim.core.classes import UNOBSERVED


def test_semantic_ratio_default_and_configurable():
    pred = np.array([[0, 1, 2, 0], [0, 0, 1, 0]], np.uint8)
    assert semantic_ratio(pred) == pytest.approx(3 / 8)
    assert semantic_ratio(pred, classes=(2,)) == pytest.approx(1 / 8)
    with pytest.raises(ValueError):
        semantic_ratio(np.zeros((0,), np.uint8))


def test_confusion_and_iou_by_hand_with_ignore():
    gt = np.array([0, 0, 0, 1, 1, 2, 255, 255], np.uint8)
    pred = np.array([0, 0, 1, 1, 2, 2, 1, 2], np.uint8)
    conf = confusion_matrix(gt, pred)
    expected = np.zeros((3, 4), np.int64)
    expected[0, 0], expected[0, 1], expected[1, 1], expected[1, 2], expected[2, 2] = 2, 1, 1, 1, 1
    np.testing.assert_array_equal(conf, expected)
    iou = iou_per_class(conf)
    # soil: tp 2, gt 3, pred 2 -> 2/3; crop: tp 1, gt 2, pred 2 -> 1/3; weed: tp 1, gt 1, pred 2 -> 1/2
    np.testing.assert_allclose(iou, [2 / 3, 1 / 3, 1 / 2])
    s = evaluate(gt, pred)
    assert s.miou == pytest.approx((2 / 3 + 1 / 3 + 1 / 2) / 3)
    assert s.miou_interest == pytest.approx((1 / 3 + 1 / 2) / 2)
    assert s.pixels == 6


def test_absent_class_is_nan_and_excluded():
    gt = np.array([0, 0, 1, 1], np.uint8)
    pred = np.array([0, 1, 1, 1], np.uint8)
    iou = iou_per_class(confusion_matrix(gt, pred))
    assert iou[0] == pytest.approx(0.5) and iou[1] == pytest.approx(2 / 3)
    assert math.isnan(iou[2])
    assert mean_iou(iou) == pytest.approx((0.5 + 2 / 3) / 2)
    assert mean_iou(iou, classes=(2,)) != mean_iou(iou, classes=(2,))  # nan


def test_prediction_outside_classes_never_matches():
    gt = np.array([0, 1, 2, 2], np.uint8)
    pred = np.array([0, UNOBSERVED, 2, UNOBSERVED], np.uint8)
    iou = iou_per_class(confusion_matrix(gt, pred))
    np.testing.assert_allclose(iou, [1.0, 0.0, 0.5])


def test_confusion_errors():
    with pytest.raises(ValueError, match="shape"):
        confusion_matrix(np.zeros(3, np.uint8), np.zeros(4, np.uint8))
    with pytest.raises(ValueError, match="outside"):
        confusion_matrix(np.array([7], np.uint8), np.array([0], np.uint8))


@pytest.mark.parametrize("num_classes", [1, 2, 3, 5])
def test_uint8_fast_path_equals_the_general_path(num_classes):
    rng = np.random.default_rng(num_classes)
    gt = rng.integers(0, num_classes, (40, 60)).astype(np.uint8)
    gt[rng.random(gt.shape) < 0.2] = 255
    pred = rng.integers(0, 256, (40, 60)).astype(np.uint8)
    fast = confusion_matrix(gt, pred, num_classes)
    general = confusion_matrix(gt.astype(np.int32), pred.astype(np.int32), num_classes)
    np.testing.assert_array_equal(fast, general)
    bad = gt.copy()
    bad[0, 0] = num_classes + 3
    with pytest.raises(ValueError, match=f"labels \\[{num_classes + 3}\\]"):
        confusion_matrix(bad, pred, num_classes)
