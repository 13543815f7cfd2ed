"""`python -m sim evaluate --weights FILE`: mIoU per GSD bin on held-out fields.

Held-out fields: procedural seed 201 (30 x 20 m, never trained on) and, when present, the
eastern 25 % of potato-north.  Renders come straight from sim.world.World at the bin-centre
GSDs; scores pool the confusion matrix of all images of a bin (pixels labelled IGNORE, e.g.
outside the held-out region, are not scored).  The per-image mean mIoU (NaN classes excluded)
is reported beside it.  The last line printed is one JSON object.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from perception.metrics import confusion_matrix, scores_from_confusion


def gsd_bin(gsd_m: float, width_cm: float = 0.5) -> str:
    """Bin label (centre, cm/px) of a GSD: 0.5 cm wide bins centred on 1.0, 1.5, ... cm/px."""
    if not (gsd_m > 0):
        raise ValueError(f"gsd_m must be > 0, got {gsd_m!r}")
    centre = round(gsd_m * 100.0 / width_cm) * width_cm
    return f"{centre:.1f}"


class ScoreAccumulator:
    """Pooled confusion and per-image mIoU per (field, GSD bin) of predictions added one at a time."""

    def __init__(self) -> None:
        self.conf: dict[tuple[str, str], np.ndarray] = {}
        self.per_image: dict[tuple[str, str], list[float]] = {}

    def add(self, name: str, gsd_m: float, labels: np.ndarray, pred: np.ndarray) -> None:
        key = (name, gsd_bin(gsd_m))
        c = confusion_matrix(labels, pred)
        self.conf[key] = self.conf.get(key, 0) + c
        m = scores_from_confusion(c).miou
        if not math.isnan(m):
            self.per_image.setdefault(key, []).append(m)

    def result(self) -> dict:
        """{field: {bin: {"miou", "miou_interest", "iou", "miou_image_mean", "images", "confusion"}}};
        "confusion": the pooled counts, rows truth, columns prediction plus the 'other' column."""
        out: dict = {}
        for (name, b), c in sorted(self.conf.items(), key=lambda kv: (kv[0][0], float(kv[0][1]))):
            s = scores_from_confusion(c)
            imgs = self.per_image.get((name, b), [])
            out.setdefault(name, {})[b] = {
                "miou": s.miou,
                "miou_interest": s.miou_interest,
                "iou": list(s.iou),
                "miou_image_mean": float(np.mean(imgs)) if imgs else float("nan"),
                "images": len(imgs),
                "confusion": np.asarray(c).tolist(),
            }
        return out


def score_samples(
    segment: Callable[..., list[np.ndarray]],
    samples: Iterable[tuple[str, float, np.ndarray, np.ndarray]],
    batch: int = 4,
    gsd_aware: bool = False,
) -> dict:
    """Scores per field and GSD bin of (field name, gsd_m, rgb, labels) samples (ScoreAccumulator.result).

    segment(images) -> labels, or with `gsd_aware` segment(images, gsds_m) (a context pass needs them)."""
    acc = ScoreAccumulator()
    pending: list[tuple[str, float, np.ndarray, np.ndarray]] = []

    def flush() -> None:
        images = [s[2] for s in pending]
        preds = segment(images, [s[1] for s in pending]) if gsd_aware else segment(images)
        for (name, gsd, _, labels), pred in zip(pending, preds):
            acc.add(name, gsd, labels, pred)
        pending.clear()

    for sample in samples:
        pending.append(sample)
        if len(pending) >= batch:
            flush()
    if pending:
        flush()
    return acc.result()


def render_heldout(per_bin: int, seed: int = 12345, include_real: bool = True, renderer: str = "auto",
                   presets: tuple[str, ...] = ("classic", "patchy"), fields: list[Path] | None = None,
                   sources: list | None = None, gsds_m: tuple[float, ...] | None = None):
    """Yield (field name, gsd, rgb, labels) renders of held-out sources at the validation GSDs.

    Default sources: procedural seed 201 of each preset and potato-north's eastern quarter; with
    `fields`, these whole field folders instead (renders at least half on labelled ground); with
    `sources` (perception.training.dataset.Source), those. gsds_m: instead of VAL_GSDS_M.
    """
    from perception.training.dataset import VAL_GSDS_M, default_sources, folder_source, render_samples
    from sim.core.camera import CameraModel
    from sim.world.world import World

    rng = np.random.default_rng(seed)
    camera = CameraModel()
    if sources is not None:
        sources = list(sources)
    elif fields:
        sources = [folder_source(Path(f), "whole", min_labelled=0.5) for f in fields]
    else:
        sources = default_sources("val", None if include_real else [], presets)
    for source in sources:
        field = source.load()
        region = source.region(field) if source.region else field.rect
        gsds = [g for g in (VAL_GSDS_M if gsds_m is None else gsds_m) for _ in range(per_bin)]
        with World(field, renderer=renderer) as world:
            for _pose, gsd, rgb, labels in render_samples(world, field, region, camera, gsds, rng,
                                                          min_labelled=source.min_labelled):
                yield source.name, gsd, rgb, labels
        del field


def format_table(scores: dict) -> str:
    lines = []
    for name, bins in scores.items():
        lines.append(f"{name}")
        lines.append("  GSD cm/px  mIoU   mIoU(crop,weed)  IoU soil/crop/weed   per-image mIoU  images")
        for b, s in bins.items():
            iou = "/".join(f"{v:.3f}" for v in s["iou"])
            lines.append(
                f"  {b:>8}  {s['miou']:.3f}  {s['miou_interest']:.3f}            {iou}  {s['miou_image_mean']:.3f}           {s['images']}"
            )
    return "\n".join(lines)


def nan_to_none(value):
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: nan_to_none(v) for k, v in value.items()}
    if isinstance(value, list):
        return [nan_to_none(v) for v in value]
    return value
