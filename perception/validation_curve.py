"""The per-GSD validation curve a set of weights carries, and the levels it says do not pay.

A descent pays only if the closer image is segmented better. Every shipped weights file records,
in its metadata, the validation mIoU per GSD bin on fields it was not trained on
(``val_miou_per_gsd_bin``: {validation field: {bin centre in cm/px: mIoU}}). A mission whose
levels include one where that curve is not above the next coarser level is warned (the descent
to that level buys time for nothing the network can show). Weights with a context pass
(perception.context_pass) record its curve beside it; a segmenter that runs the pass is judged on
that curve.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np


@dataclass(frozen=True)
class LevelCheck:
    """The validation curve at one level and at the next coarser one."""

    gsd_cm: float
    coarser_gsd_cm: float
    miou: float
    coarser_miou: float

    @property
    def pays(self) -> bool:
        return self.miou > self.coarser_miou

    def describe(self) -> str:
        return (f"{self.gsd_cm:g} cm/px: validation mIoU {self.miou:.3f}, not above {self.coarser_miou:.3f} "
                f"at the next coarser level {self.coarser_gsd_cm:g} cm/px")


def validation_curve(meta: Mapping[str, Any], context_pass: bool = False) -> tuple[np.ndarray, np.ndarray] | None:
    """(bin centres in cm/px, mIoU averaged over the validation fields), or None when not recorded.

    Only bins every validation field has are kept, so a field missing one bin cannot bend the curve.
    context_pass: the curve of the weights run with their context pass, where they record one.
    """
    record = meta.get("context_pass")
    if context_pass and isinstance(record, Mapping) and "val_miou_per_gsd_bin" in record:
        meta = record
    per_field = meta.get("val_miou_per_gsd_bin")
    if not isinstance(per_field, Mapping) or not per_field:
        return None
    curves = [{float(b): float(v) for b, v in bins.items()} for bins in per_field.values() if isinstance(bins, Mapping)]
    if not curves:
        return None
    common = sorted(set.intersection(*(set(c) for c in curves)))
    if len(common) < 2:
        return None
    return np.array(common), np.array([np.mean([c[b] for c in curves]) for b in common])


def level_checks(meta: Mapping[str, Any], levels_cm: Sequence[float], context_pass: bool = False) -> list[LevelCheck]:
    """Each level against the next coarser level, on the weights' validation curve.

    The curve is interpolated linearly between its bins; levels outside the bins it covers are
    not checked (the curve says nothing there). Empty when the metadata has no curve.
    """
    curve = validation_curve(meta, context_pass)
    if curve is None:
        return []
    bins, miou = curve
    levels = sorted(float(v) for v in levels_cm)
    inside = [g for g in levels if bins[0] - 1e-9 <= g <= bins[-1] + 1e-9]
    return [LevelCheck(fine, coarse, float(np.interp(fine, bins, miou)), float(np.interp(coarse, bins, miou)))
            for fine, coarse in zip(inside, inside[1:])]


def levels_that_do_not_pay(meta: Mapping[str, Any], levels_cm: Sequence[float],
                           context_pass: bool = False) -> list[LevelCheck]:
    """The levels whose validation mIoU is not above that of the next coarser level."""
    return [c for c in level_checks(meta, levels_cm, context_pass) if not c.pays]
