"""The class table: label ids, names, the classes of interest and their display colours.

Label rasters are uint8: 0 soil, 1 crop, 2 weed; 255 (IGNORE) means no data (outside the
surveyed field, never scored); 254 (UNOBSERVED) marks fused-map cells no image has seen, which
scoring treats as a class that never matches.
"""
from __future__ import annotations

import numpy as np

SOIL, CROP, WEED = 0, 1, 2
IGNORE = 255
UNOBSERVED = 254
CLASS_NAMES = {SOIL: "soil", CROP: "crop", WEED: "weed"}
ALL_CLASSES: tuple[int, ...] = (SOIL, CROP, WEED)
CLASSES_OF_INTEREST: tuple[int, ...] = (CROP, WEED)
"""Vegetation: the semantic ratio sigma is the share of pixels predicted as one of these."""

LABEL_COLOURS = np.zeros((256, 3), dtype=np.uint8)
LABEL_COLOURS[SOIL] = (120, 84, 60)  # brown
LABEL_COLOURS[CROP] = (40, 190, 40)  # green
LABEL_COLOURS[WEED] = (230, 40, 40)  # red
LABEL_COLOURS[UNOBSERVED] = (70, 70, 70)  # dark grey: never seen
LABEL_COLOURS[IGNORE] = (150, 150, 150)  # light grey: no data
"""RGB display colour per label value (unknown values black)."""


def colourise(labels: np.ndarray) -> np.ndarray:
    """H x W uint8 labels -> H x W x 3 RGB for display."""
    return LABEL_COLOURS[labels]


def label_thumbnail(labels: np.ndarray, max_width: int, max_height: int) -> tuple[np.ndarray, int]:
    """(nearest-neighbour thumbnail, stride) of a label raster within max_width x max_height.

    Sampling, not averaging, keeps class labels unblended.
    """
    step = max(1, int(np.ceil(max(labels.shape[1] / max_width, labels.shape[0] / max_height))))
    return labels[step // 2::step, step // 2::step], step
