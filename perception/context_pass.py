"""The context pass: a fine image also segmented shrunk to a coarser GSD, the two averaged.

Why: at 1-1.5 cm/px the network sees a weed's leaves with soil between them, where the WeedMap
labels (and its own training at coarser GSDs) call the whole plant weed; a 480 x 360 image at
1 cm/px also holds little row context. The same image shrunk to about 2.5 cm/px shows the plants
at the scale the network is surest of, and averaging its class probabilities (upsampled back)
with the full-resolution pass keeps the fine image's detail at the edges while filling the
plants. The shrunk pass costs (gsd / context gsd)^2 of the full pass: a quarter more at
1.25 cm/px, less below. On the CIR weights' validation field (weedmap-b's southern 20 %,
`python -m sim context-pass`) it raised the 1 cm/px bin's mIoU from 0.666 to 0.690 and left 2.5
cm/px and coarser untouched (they get no context pass).

A set of weights carries its context pass in its metadata (``context_pass``: the context GSD, the
weight of the shrunk pass and the validation curve it was chosen on); weights without one run
single-pass. The pass needs the image's GSD, which only the caller knows (a capture's gsd_m).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import torch

METADATA_KEY = "context_pass"
SETTINGS = ("weights", "off")
"""What a caller asks for: the context pass the weights record (none where they record none), or none."""
MAX_SHRINK = 0.95
"""Images less than 5 % finer than the context GSD get no context pass (it would see the same)."""


@dataclass(frozen=True)
class ContextPass:
    """Segment images finer than `gsd_m` again at `gsd_m` and give that pass `weight` of the average."""

    gsd_m: float
    weight: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gsd_m) and self.gsd_m > 0):
            raise ValueError(f"context pass: gsd_m must be a positive GSD in metres, got {self.gsd_m!r}")
        if not (0.0 < self.weight < 1.0):
            raise ValueError(f"context pass: weight must lie strictly between 0 and 1, got {self.weight!r}")

    def scale(self, gsd_m: float) -> float | None:
        """The shrink factor for an image of this GSD, or None when it gets no context pass."""
        if not (math.isfinite(gsd_m) and gsd_m > 0):
            raise ValueError(f"context pass: an image's gsd_m must be a positive GSD in metres, got {gsd_m!r}")
        s = gsd_m / self.gsd_m
        return s if s < MAX_SHRINK else None

    def describe(self) -> str:
        return f"context pass at {self.gsd_m * 100:g} cm/px, weight {self.weight:g}"

    def to_record(self) -> dict[str, float]:
        return {"gsd_cm": round(self.gsd_m * 100.0, 6), "weight": self.weight}


def from_metadata(meta: Mapping[str, Any], where: str) -> ContextPass | None:
    """The context pass a weights metadata records, None when it records none; ValueError naming `where`."""
    record = meta.get(METADATA_KEY)
    if record is None:
        return None
    if not isinstance(record, Mapping) or "gsd_cm" not in record or "weight" not in record:
        raise ValueError(f"{where}: {METADATA_KEY} must be a dict with 'gsd_cm' and 'weight', got {record!r}")
    try:
        return ContextPass(float(record["gsd_cm"]) / 100.0, float(record["weight"]))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {METADATA_KEY}: {exc}") from None


def resolve(setting: str | ContextPass, meta: Mapping[str, Any], where: str) -> ContextPass | None:
    """The context pass to run for a setting ("weights", "off" or a ContextPass) and weights metadata."""
    if isinstance(setting, ContextPass):
        return setting
    if setting not in SETTINGS:
        raise ValueError(f"context_pass: expected one of {', '.join(SETTINGS)} or a ContextPass, got {setting!r}")
    return None if setting == "off" else from_metadata(meta, where)


SIZE_STEP_PX = 8
"""Shrunk sizes are multiples of 8 px: the network needs no padding, and a capture whose GSD is a
little off its level's (the flown altitude) keeps its level's shape, so no graph is traced in flight."""


def shrunk_size(height: int, width: int, scale: float) -> tuple[int, int]:
    """(height, width) of an image shrunk by `scale`, each rounded to a multiple of SIZE_STEP_PX."""
    def side(n: int) -> int:
        return max(SIZE_STEP_PX, round(n * scale / SIZE_STEP_PX) * SIZE_STEP_PX)
    return side(height), side(width)


def shrink(image: np.ndarray, scale: float) -> np.ndarray:
    """H x W x 3 uint8 shrunk by `scale` (< 1) with area averaging, as a coarser camera would see it."""
    h, w = shrunk_size(image.shape[0], image.shape[1], scale)
    return np.ascontiguousarray(cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA))


def margin_confidence(probabilities: torch.Tensor, dim: int) -> torch.Tensor:
    """uint8 confidence of class probabilities along `dim`: the margin of the best class over the
    second, 0..255 for 0..1 (the planner's uncertainty; the Segmenter's traced graph computes it too)."""
    top2 = probabilities.topk(2, dim=dim).values
    return ((top2.select(dim, 0) - top2.select(dim, 1)) * 255.0).round().to(torch.uint8)


def average(fine: torch.Tensor, context: torch.Tensor, weight: float) -> torch.Tensor:
    """Class probabilities C x H x W of the full pass and C x h x w of the shrunk pass -> their average,
    C x H x W, the shrunk pass upsampled bilinearly to H x W and given `weight`."""
    up = torch.nn.functional.interpolate(context[None].float(), size=tuple(fine.shape[-2:]), mode="bilinear",
                                         align_corners=False)[0]
    return (1.0 - weight) * fine.float() + weight * up


def fuse(fine: torch.Tensor, context: torch.Tensor, weight: float) -> tuple[np.ndarray, np.ndarray]:
    """uint8 labels and confidences (margin_confidence) of the two passes' average (`average`)."""
    p = average(fine, context, weight)
    return p.argmax(dim=0).to(torch.uint8).cpu().numpy(), margin_confidence(p, 0).cpu().numpy()
