"""ERFNet inference on one 480 x 360 image: the fast path (bf16 where supported) and fp32."""
from __future__ import annotations

import os
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from perception.erfnet import ERFNet
from perception.inference import Segmenter
from perception.weights import DEFAULT_WEIGHTS


def median_segment_ms(seg: Segmenter, image: np.ndarray, repeats: int) -> float:
    seg.segment(image)  # trace + warm-up
    seg.segment(image)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        seg.segment(image)
        times.append((time.perf_counter() - t0) * 1000.0)
    return statistics.median(times)


def bench_segment(weights: str | Path | None = None, repeats: int = 15) -> dict:
    """Median ms to segment one 480 x 360 image (batch 1): bf16 path (where supported) and fp32.

    Uses the shipped weights when present (speed does not depend on the values), else a
    random-initialised ERFNet.
    """
    path = Path(weights) if weights is not None else DEFAULT_WEIGHTS
    if weights is None and not path.is_file():
        torch.manual_seed(0)
        kwargs: dict = {"model": ERFNet().eval()}
        source = "random-init"
    else:
        kwargs = {"weights": path}
        source = str(path)
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, size=(360, 480, 3), dtype=np.uint8)
    result: dict = {"segment_weights": source, "segment_threads": os.cpu_count() or 1}
    fast = Segmenter(precision="auto", **kwargs)
    result["segment_precision"] = fast.precision
    result["segment_ms"] = round(median_segment_ms(fast, image, repeats), 2)
    fp32 = Segmenter(precision="fp32", **kwargs)
    result["segment_ms_fp32"] = round(median_segment_ms(fp32, image, repeats), 2)
    return result
