"""Choosing a context pass (perception.context_pass) on validation renders.

Why a search: the context GSD and the weight of the shrunk pass are two numbers fitted to data, so
they are fitted on the weights' validation field (never a test field) and recorded with the
weights. Each candidate is scored by the mean pooled mIoU over the GSD bins a mission flies
(1-3 cm/px); the best wins only if it beats the single pass on that score.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from perception.context_pass import ContextPass, average, shrink
from perception.training.evaluate import ScoreAccumulator

MISSION_BINS = ("1.0", "1.5", "2.0", "2.5", "3.0")


@dataclass(frozen=True)
class Candidate:
    """One context pass (None: the single pass) and its validation scores."""

    context: ContextPass | None
    scores: dict  # ScoreAccumulator.result()
    score: float  # mean pooled mIoU over the mission bins, averaged over the validation fields

    def curve(self) -> dict[str, dict[str, float]]:
        """{validation field: {bin: pooled mIoU}}: the curve recorded with the weights."""
        return {field: {b: round(float(s["miou"]), 4) for b, s in bins.items()} for field, bins in self.scores.items()}


def mission_score(scores: dict, bins: Sequence[str] = MISSION_BINS) -> float:
    """Mean pooled mIoU over `bins` (those a field has), averaged over the fields."""
    per_field = [np.mean([s[b]["miou"] for b in bins if b in s]) for s in scores.values() if any(b in s for b in bins)]
    if not per_field:
        raise ValueError(f"no validation render falls in the mission bins {', '.join(bins)} cm/px")
    return float(np.mean(per_field))


def score_candidates(probabilities, samples: Iterable[tuple[str, float, np.ndarray, np.ndarray]],
                     contexts: Sequence[ContextPass]) -> list[Candidate]:
    """The single pass and every context pass, scored on the same renders.

    probabilities(image) -> C x H x W class probabilities of one single pass (Segmenter.probabilities);
    each image's full pass is computed once and each context GSD's shrunk pass once for all weights.
    """
    keys: list[ContextPass | None] = [None, *contexts]
    acc = {k: ScoreAccumulator() for k in keys}
    for name, gsd, rgb, labels in samples:
        full = probabilities(rgb)
        single = full.argmax(dim=0).to(torch.uint8).numpy()
        acc[None].add(name, gsd, labels, single)
        shrunk: dict[float, torch.Tensor] = {}
        for c in contexts:
            scale = c.scale(gsd)
            if scale is None:
                pred = single
            else:
                if c.gsd_m not in shrunk:
                    shrunk[c.gsd_m] = probabilities(shrink(rgb, scale))
                pred = average(full, shrunk[c.gsd_m], c.weight).argmax(dim=0).to(torch.uint8).numpy()
            acc[c].add(name, gsd, labels, pred)
    out = []
    for k in keys:
        scores = acc[k].result()
        out.append(Candidate(k, scores, mission_score(scores)))
    return out


def best(candidates: Sequence[Candidate]) -> Candidate:
    """The highest-scoring candidate; the single pass (the first) wins ties."""
    top = candidates[0]
    for c in candidates[1:]:
        if c.score > top.score:
            top = c
    return top
