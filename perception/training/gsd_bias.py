"""Per-GSD-bin logit offsets: the weights-metadata record and the lookup of a capture's offsets.

Why: one set of per-class offsets (perception.training.calibrate) is fitted over all GSDs at
once, so a network whose crop/weed balance drifts with the GSD keeps the drift. The record
``logit_bias_per_gsd_bin`` holds one offset vector per 0.5 cm GSD bin, added to the logits on
top of whatever offsets are already folded into the output layer. Measured on the test fields it
flattens the GSD curves instead of steepening them (README, Perception), so it is a diagnosis
tool only: GsdCalibratedSegmenter applies it, eagerly, given the capture's GSD; the runtime
Segmenter does not know it.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
import torch

from perception.training.evaluate import gsd_bin

METADATA_KEY = "logit_bias_per_gsd_bin"


def validate_gsd_bias(record: Any, num_classes: int, where: str) -> dict[float, tuple[float, ...]]:
    """{bin centre in cm/px: offsets} of a metadata record {"values": {"1.0": [C floats], ...}, ...}."""
    values = record.get("values") if isinstance(record, dict) else None
    if not isinstance(values, dict) or not values:
        raise ValueError(f"{where}: {METADATA_KEY} must be a dict with a non-empty 'values' dict of GSD bins, got {record!r}")
    table: dict[float, tuple[float, ...]] = {}
    for key, vec in values.items():
        try:
            centre = float(key)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: {METADATA_KEY} bin {key!r} is not a GSD in cm/px") from None
        if not (isinstance(vec, (list, tuple)) and len(vec) == num_classes and all(math.isfinite(float(v)) for v in vec)):
            raise ValueError(f"{where}: {METADATA_KEY} bin {key!r} needs {num_classes} finite offsets, got {vec!r}")
        table[centre] = tuple(float(v) for v in vec)
    return table


def bias_for_gsd(table: dict[float, tuple[float, ...]], gsd_m: float) -> tuple[float, tuple[float, ...]]:
    """(bin centre used, offsets) for a capture at gsd_m: its own 0.5 cm bin, or the nearest
    fitted bin when that one was not fitted (no extrapolation beyond the fitted range)."""
    if not table:
        raise ValueError("bias_for_gsd: empty table")
    if not (isinstance(gsd_m, (int, float)) and math.isfinite(gsd_m) and gsd_m > 0):
        raise ValueError(f"gsd_m must be a finite GSD > 0 in m/px, got {gsd_m!r}")
    own = float(gsd_bin(float(gsd_m)))
    centres = np.array(sorted(table))
    centre = float(centres[int(np.argmin(np.abs(centres - own)))])
    return centre, table[centre]


class GsdCalibratedSegmenter:
    """A Segmenter's logits plus the offsets of the capture's GSD bin (diagnosis only; eager)."""

    def __init__(self, segmenter, batch: int = 4) -> None:
        where = f"weights metadata of {segmenter.weights_path}" if segmenter.weights_path else "Segmenter"
        if segmenter.metadata.get(METADATA_KEY) is None:
            raise ValueError(f"the {where} has no {METADATA_KEY} "
                             "(fit one with python -m sim calibrate --per-gsd-bin)")
        self.segmenter, self.batch = segmenter, int(batch)
        self.table = validate_gsd_bias(segmenter.metadata[METADATA_KEY], segmenter.num_classes, where)

    def segment(self, images: Sequence[np.ndarray] | np.ndarray, gsd_m: float | None = None):
        """Labels of images of one size taken at gsd_m (m/px): an N x H x W x 3 array gives N x H x W,
        a list gives a list, one H x W x 3 image gives H x W."""
        if gsd_m is None:
            raise ValueError("gsd_m: per-GSD calibration needs the images' GSD (m/px)")
        _, offsets = bias_for_gsd(self.table, gsd_m)
        single = isinstance(images, np.ndarray) and images.ndim == 3
        arr = images[None] if single else np.stack(list(images)) if not isinstance(images, np.ndarray) else images
        bias = torch.tensor(offsets, dtype=torch.float32).view(1, -1, 1, 1)
        labels = np.concatenate([(self.segmenter.logits(arr[i:i + self.batch]) + bias).argmax(dim=1).to(torch.uint8).numpy()
                                 for i in range(0, len(arr), self.batch)])
        if single:
            return labels[0]
        return labels if isinstance(images, np.ndarray) else list(labels)
