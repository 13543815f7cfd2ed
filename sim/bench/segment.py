"""ERFNet inference on 480 x 360 images: the median, its tail over varied images, and under load.

- segment_precision / segment_precision_reason: what precision "auto" chose on this machine
  (perception.precision) and why; segment_precision_measure_s / _overhead_s: what measuring it
  took here, all and beyond the warm-up (0 when the choice came from the cache or needed no
  measurement); segment_device: cpu or cuda.
- segment_ms / segment_ms_fp32 / segment_ms_bf16: median of one random image, the chosen
  precision, fp32, and bf16 where this device runs bf16 at all (oneDNN's claim on a CPU).
- segment_ms_median / segment_ms_p99: over a varied set, renders of the default field at every
  GSD level and several yaws plus all-black and half-black (half no-data) images, each segmented
  several times in shuffled order, as a mission meets them.
- segment_ms_loaded: the same set's median while one busy sibling process (a CPU-bound loop)
  runs beside it; segment_ms_loaded_ratio is that over the quiet median.
- segment_context_ms: {GSD level: median ms} of one image through the CIR weights with their
  context pass (perception.context_pass) at each level, beside segment_context_ms_single, the
  same weights single-pass (the levels at and above the context GSD get no pass).
"""
from __future__ import annotations

import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from perception.erfnet import ERFNet
from perception.inference import Segmenter, precision_candidates
from perception.weights import CIR_WEIGHTS, DEFAULT_WEIGHTS
from sim.core.camera import CameraModel
from sim.core.pose import Pose

GSDS_CM = (1.0, 1.5, 2.0, 2.5, 3.0)
BUSY_LOOP = "while True: pass"


def median_segment_ms(seg: Segmenter, image: np.ndarray, repeats: int, gsd_m: float | None = None) -> float:
    seg.segment(image, gsd_m)  # trace + warm-up
    seg.segment(image, gsd_m)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        seg.segment(image, gsd_m)
        times.append((time.perf_counter() - t0) * 1000.0)
    return statistics.median(times)


def varied_images(field_spec: str = "synthetic:0", per_gsd: int = 4) -> list[np.ndarray]:
    """Renders at every GSD level and several yaws, an all-black image and a half-black one."""
    from sim.world.field_io import resolve_field
    from sim.world.world import World

    field = resolve_field(field_spec)
    camera = CameraModel()
    rng = np.random.default_rng(0)
    images = []
    with World(field) as world:
        for g in GSDS_CM:
            z = camera.altitude_for_gsd(g / 100.0)
            for _ in range(per_gsd):
                x, y = rng.uniform(0.2, 0.8) * field.width_m, rng.uniform(0.2, 0.8) * field.height_m
                images.append(world.capture(camera, Pose(x, y, z, float(rng.uniform(-np.pi, np.pi)))).rgb)
    black = np.zeros_like(images[0])
    half = images[len(images) // 2].copy()
    half[:, half.shape[1] // 2:] = 0
    return images + [black, half]


def context_pass_ms(image: np.ndarray, repeats: int, device: str = "auto") -> dict:
    """Median ms of one image per GSD level with the CIR weights' context pass, and single-pass."""
    seg = Segmenter(CIR_WEIGHTS, precision="auto", device=device)
    return {"segment_context_pass": seg.context.describe() if seg.context else "off",
            "segment_context_ms": {f"{g:g}": round(median_segment_ms(seg, image, repeats, g / 100.0), 2) for g in GSDS_CM},
            "segment_context_ms_single": round(median_segment_ms(seg, image, repeats), 2)}


def time_images(seg: Segmenter, images: list[np.ndarray], rounds: int) -> list[float]:
    """ms per call over `rounds` shuffled passes through the images (after one untimed pass)."""
    for img in images:
        seg.segment(img)
    rng = np.random.default_rng(1)
    times = []
    for _ in range(rounds):
        for i in rng.permutation(len(images)):
            t0 = time.perf_counter()
            seg.segment(images[i])
            times.append((time.perf_counter() - t0) * 1000.0)
    return times


def bench_segment(weights: str | Path | None = None, repeats: int = 15, rounds: int = 3, device: str = "auto") -> dict:
    """The numbers of the module docstring. Uses the shipped weights when present (speed does
    not depend on the values), else a random-initialised ERFNet."""
    path = Path(weights) if weights is not None else DEFAULT_WEIGHTS
    if weights is None and not path.is_file():
        torch.manual_seed(0)
        kwargs: dict = {"model": ERFNet().eval()}
        source = "random-init"
    else:
        kwargs = {"weights": path}
        source = str(path)
    image = np.random.default_rng(0).integers(0, 256, size=(360, 480, 3), dtype=np.uint8)
    fast = Segmenter(precision="auto", device=device, **kwargs)
    fast.warmup(*image.shape[:2])  # settles "auto" on the real shape: cached, or measured now
    choice = fast.precision_choice
    result: dict = {"segment_weights": source, "segment_threads": fast.max_threads, "segment_device": fast.device,
                    "segment_precision": fast.precision, "segment_precision_reason": fast.precision_reason,
                    "segment_precision_measure_s": choice.measure_s,
                    "segment_precision_overhead_s": choice.overhead_s}
    result["segment_ms"] = round(median_segment_ms(fast, image, repeats), 2)
    images = varied_images()
    quiet = time_images(fast, images, rounds)
    result["segment_ms_median"] = round(statistics.median(quiet), 2)
    result["segment_ms_p99"] = round(float(np.percentile(quiet, 99)), 2)
    result["segment_images"] = len(quiet)
    sibling = subprocess.Popen([sys.executable, "-c", BUSY_LOOP])
    try:
        time.sleep(0.5)
        loaded = time_images(fast, images, rounds)
    finally:
        sibling.kill()
        sibling.wait()
    result["segment_ms_loaded"] = round(statistics.median(loaded), 2)
    result["segment_ms_loaded_p99"] = round(float(np.percentile(loaded, 99)), 2)
    result["segment_ms_loaded_ratio"] = round(result["segment_ms_loaded"] / result["segment_ms_median"], 2)
    for precision in precision_candidates(fast.device):
        other = Segmenter(precision=precision, device=device, **kwargs)
        result[f"segment_ms_{precision}"] = round(median_segment_ms(other, image, repeats), 2)
    if CIR_WEIGHTS.is_file():
        result.update(context_pass_ms(image, repeats, device))
    return result
