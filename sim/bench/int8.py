"""The int8 trial of issue 19: is post-training int8 ERFNet (perception.quantise) worth shipping?

Calibrated on renders of the training fields only (procedural seeds TRAIN_SEEDS, the training
preset, GSDs uniform in the training range); scored on renders of the validation field (seed
VAL_SEEDS[0], never trained or calibrated on) at 1, 2 and 3 cm/px with perception.training.evaluate.
Times are interleaved per image (float and int8 alternating, on the same renders) so that a
load change on a shared machine hits both alike: the ratio is the figure, not the ms.

The rule (verdict): ship only if at least 1.3x faster than the best float path, labels agreeing
with fp32 on at least 98 % of pixels, and every per-GSD-bin mIoU within 0.005 of fp32's.
"""
from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable, Sequence

import numpy as np

MIN_SPEEDUP = 1.3
MIN_AGREEMENT = 0.98
MAX_MIOU_DROP = 0.005
EVAL_GSDS_M = (0.010, 0.020, 0.030)


def verdict(speedup: float, agreement: float, miou_float: dict[str, float], miou_int8: dict[str, float],
            min_speedup: float = MIN_SPEEDUP, min_agreement: float = MIN_AGREEMENT,
            max_miou_drop: float = MAX_MIOU_DROP) -> tuple[bool, list[str]]:
    """(ship, reasons it fails): the issue's rule on measured figures. A bin missing from
    either side, or a NaN figure, fails (nothing measured is nothing shown)."""
    if not miou_float:
        raise ValueError("miou_float: expected at least one GSD bin, got none")
    failures = []
    if not (speedup >= min_speedup):
        failures.append(f"speed-up {speedup:.2f}x < {min_speedup}x")
    if not (agreement >= min_agreement):
        failures.append(f"pixel agreement {agreement:.2%} < {min_agreement:.0%}")
    for b in sorted(set(miou_float) | set(miou_int8), key=float):
        f, q = miou_float.get(b, math.nan), miou_int8.get(b, math.nan)
        if not (f - q <= max_miou_drop + 1e-9):  # "within" includes the margin, despite float rounding
            failures.append(f"GSD bin {b} cm/px: mIoU {q:.4f} vs fp32 {f:.4f} (drop {f - q:+.4f} > {max_miou_drop})")
    return not failures, failures


def pixel_agreement(a: Sequence[np.ndarray], b: Sequence[np.ndarray]) -> float:
    """Share of pixels with the same label over pairs of label images."""
    if len(a) != len(b) or not a:
        raise ValueError(f"label lists: expected the same non-zero length, got {len(a)} and {len(b)}")
    same = sum(int(np.count_nonzero(x == y)) for x, y in zip(a, b))
    return same / sum(int(x.size) for x in a)


def interleaved_ms(runs: dict[str, Callable[[np.ndarray], object]], images: Sequence[np.ndarray],
                   repeats: int) -> dict[str, list[float]]:
    """ms per call of each run on images[i % len], the runs alternating (order reversed every
    other repeat) so that both see the same load."""
    names = list(runs)
    out: dict[str, list[float]] = {n: [] for n in names}
    for i in range(repeats):
        img = images[i % len(images)]
        for n in (names if i % 2 == 0 else names[::-1]):
            t0 = time.perf_counter()
            runs[n](img)
            out[n].append((time.perf_counter() - t0) * 1000.0)
    return out


def _render(source, gsds: Sequence[float], rng: np.random.Generator, renderer: str):
    from perception.training.dataset import render_samples
    from sim.core.camera import CameraModel
    from sim.world.world import World

    field = source.load()
    region = source.region(field) if source.region else field.rect
    with World(field, renderer=renderer) as world:
        for _pose, gsd, rgb, labels in render_samples(world, field, region, CameraModel(), gsds, rng,
                                                      min_labelled=source.min_labelled):
            yield source.name, gsd, rgb, labels


def calibration_renders(n: int, seed: int = 0, renderer: str = "auto") -> list[np.ndarray]:
    """n RGB renders of the procedural training fields, spread over them, at training GSDs."""
    from perception.training.dataset import GSD_RANGE_M, default_sources

    if n < 1:
        raise ValueError(f"n: expected at least 1 calibration image, got {n}")
    rng = np.random.default_rng(seed)
    sources = default_sources("train", real_fields=[])
    images = []
    for k, source in enumerate(sources):
        count = n // len(sources) + (1 if k < n % len(sources) else 0)
        gsds = rng.uniform(*GSD_RANGE_M, size=count)
        images += [rgb for _, _, rgb, _ in _render(source, gsds, rng, renderer)]
    return images


def heldout_renders(per_gsd: int, seed: int = 12345, renderer: str = "auto",
                    gsds: Sequence[float] = EVAL_GSDS_M) -> list[tuple[str, float, np.ndarray, np.ndarray]]:
    """(field, gsd, rgb, labels) renders of the validation field at each GSD, per_gsd each."""
    from perception.training.dataset import VAL_SEEDS, procedural_source

    if per_gsd < 1:
        raise ValueError(f"per_gsd: expected at least 1 image per GSD, got {per_gsd}")
    rng = np.random.default_rng(seed)
    wanted = [g for g in gsds for _ in range(per_gsd)]
    return list(_render(procedural_source(VAL_SEEDS[0]), wanted, rng, renderer))


def _lookup(samples, labels: Sequence[np.ndarray]) -> Callable[[list[np.ndarray]], list[np.ndarray]]:
    """A segment function for score_samples that returns labels already computed for these
    samples' images (the same array objects), so no image is segmented twice."""
    by_id = {id(s[2]): lab for s, lab in zip(samples, labels)}
    return lambda images: [by_id[id(img)] for img in images]


def run_trial(weights=None, calib: int = 32, per_gsd: int = 16, repeats: int = 8, threads: int = 2,
              renderer: str = "auto", keep_float: Sequence[str] = (), backend: str = "x86",
              log: Callable[[str], None] = lambda s: None) -> dict:
    """The measured trial; returns the figures and the verdict (JSON-ready)."""
    import torch

    from perception.inference import Segmenter, precision_candidates
    from perception.quantise import Int8Segmenter
    from perception.training.evaluate import score_samples
    from perception.weights import DEFAULT_WEIGHTS, load_weights

    weights = weights or DEFAULT_WEIGHTS
    t0 = time.perf_counter()
    calib_imgs = calibration_renders(calib, renderer=renderer)
    heldout = heldout_renders(per_gsd, renderer=renderer)
    log(f"rendered {len(calib_imgs)} calibration + {len(heldout)} held-out images in {time.perf_counter() - t0:.1f} s")

    floats = {p: Segmenter(weights, precision=p, threads=threads) for p in precision_candidates("cpu")}
    for seg in floats.values():
        seg.warmup()
    net, meta = load_weights(weights)
    t0 = time.perf_counter()
    int8 = Int8Segmenter(net, meta["input_normalisation"], calib_imgs, keep_float, backend)
    quantise_s = time.perf_counter() - t0
    torch.set_num_threads(threads)
    for _ in range(2):  # first runs (weight packing), as the float paths' warm-up
        int8.segment_array(heldout[0][2][None])
    log(f"quantised (prepare + calibrate on {len(calib_imgs)} + convert) in {quantise_s:.1f} s")

    runs = {p: (lambda img, s=s: s.segment_array(img[None])) for p, s in floats.items()}
    runs["int8"] = lambda img: int8.segment_array(img[None])
    times = interleaved_ms(runs, [s[2] for s in heldout], repeats)
    ms = {n: statistics.median(t) for n, t in times.items()}
    best_float = min((p for p in floats), key=lambda p: ms[p])
    speedup = ms[best_float] / ms["int8"]
    log(f"ms per image (median of {repeats}, interleaved): " + ", ".join(f"{n} {v:.0f}" for n, v in ms.items()))

    fp32 = floats.get("fp32") or Segmenter(weights, precision="fp32", threads=threads)
    # one image at a time, as a mission segments; each render's labels computed once and scored
    labels_fp32 = [fp32.segment_array(s[2][None])[0] for s in heldout]
    labels_int8 = int8.segment([s[2] for s in heldout])
    agreement = pixel_agreement(labels_fp32, labels_int8)
    scores_fp32 = score_samples(_lookup(heldout, labels_fp32), heldout)
    scores_int8 = score_samples(_lookup(heldout, labels_int8), heldout)
    field = heldout[0][0]
    miou_fp32 = {b: s["miou"] for b, s in scores_fp32[field].items()}
    miou_int8 = {b: s["miou"] for b, s in scores_int8[field].items()}
    ship, failures = verdict(speedup, agreement, miou_fp32, miou_int8)
    return {
        "weights": str(weights), "image": "480x360", "threads": threads, "backend": f"torch FX, engine {backend}",
        "keep_float": list(keep_float), "calibration_images": len(calib_imgs), "calibration_fields": "procedural training seeds (train split)",
        "heldout_field": field, "heldout_images_per_gsd": per_gsd, "repeats": repeats,
        "ms": {n: round(v, 1) for n, v in ms.items()}, "best_float": best_float,
        "speedup": round(speedup, 3), "quantise_s": round(quantise_s, 1),
        "pixel_agreement": round(agreement, 5),
        "miou_fp32": {b: round(v, 4) for b, v in miou_fp32.items()},
        "miou_int8": {b: round(v, 4) for b, v in miou_int8.items()},
        "miou_drop_worst": round(max(miou_fp32[b] - miou_int8.get(b, math.nan) for b in miou_fp32), 4),
        "ship": ship, "failures": failures,
    }
