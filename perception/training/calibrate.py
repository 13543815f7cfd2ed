"""`python -m sim calibrate`: fit per-class logit offsets on a calibration field and fold
them into the network's last layer.

Why: training uses class-weighted cross-entropy, so the network's logits are shifted towards the
rare classes by about log(w_c) (logit adjustment, Menon et al. 2021). For small weeds that shift
turns soil around every weed patch into weed: precision, and with it IoU, drops. A constant
offset b_c per class undoes it. The offsets are chosen to maximise the mean over GSD bins of the
pooled mIoU on renders of a field that is neither trained nor evaluated on
(`python -m sim train-data --split calib`), by a coarse-to-fine grid search over
(b_crop, b_weed) with b_soil = 0.

The offsets are added to the bias of ERFNet's output layer, so the calibrated weights are an
ordinary weights file: inference is unchanged and costs nothing extra. The metadata records the
offsets, the calibration field and the scores before and after.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from perception.erfnet import ERFNet
from perception.metrics import iou_per_class, mean_iou
from perception.training.dataset import load_pair, read_manifest, read_summary
from perception.training.evaluate import gsd_bin
from perception.weights import load_weights, save_weights
from sim.core.classes import IGNORE

COARSE_GRID = tuple(float(v) for v in np.round(np.arange(-3.0, 1.0001, 0.25), 3))
FINE_STEP = 0.05


def confusion_torch(labels: torch.Tensor, pred: torch.Tensor, num_classes: int) -> np.ndarray:
    """C x C confusion (rows ground truth) of flat label / prediction tensors; labels already valid."""
    idx = labels.to(torch.int64) * num_classes + pred.to(torch.int64)
    return torch.bincount(idx, minlength=num_classes * num_classes).reshape(num_classes, num_classes).numpy()


def binned_miou(
    logits_by_bin: dict[str, torch.Tensor], labels_by_bin: dict[str, torch.Tensor], bias: Sequence[float]
) -> tuple[float, dict[str, float]]:
    """Mean over bins of the pooled mIoU (all classes) with `bias` added to the logits, and per bin.

    logits_by_bin[b]: P x C float logits of the bin's pixels; labels_by_bin[b]: P ground-truth labels.
    """
    b = torch.as_tensor(np.asarray(bias, dtype=np.float32))
    per_bin: dict[str, float] = {}
    for key, logits in logits_by_bin.items():
        c = logits.shape[1]
        pred = (logits + b).argmax(dim=1)
        per_bin[key] = mean_iou(iou_per_class(confusion_torch(labels_by_bin[key], pred, c)))
    values = [v for v in per_bin.values() if not np.isnan(v)]
    return (float(np.mean(values)) if values else float("nan")), per_bin


def search_logit_bias(
    logits_by_bin: dict[str, torch.Tensor],
    labels_by_bin: dict[str, torch.Tensor],
    grid: Sequence[float] = COARSE_GRID,
    grid_weed: Sequence[float] | None = None,
) -> tuple[np.ndarray, float]:
    """(bias, objective): offsets (0, b_crop, b_weed), b_crop from `grid` and b_weed from `grid_weed`
    (default: `grid`), maximising binned_miou.

    Ties go to the offsets closest to zero, so a network that needs no correction keeps zero.
    """
    if not logits_by_bin:
        raise ValueError("search_logit_bias: no calibration pixels")
    num_classes = next(iter(logits_by_bin.values())).shape[1]
    if num_classes != 3:
        raise ValueError(f"search_logit_bias: the grid search is written for 3 classes, got {num_classes}")
    best, best_key = None, None
    for b1 in sorted(float(g) for g in grid):
        for b2 in sorted(float(g) for g in (grid if grid_weed is None else grid_weed)):
            score, _ = binned_miou(logits_by_bin, labels_by_bin, (0.0, b1, b2))
            key = (score, -(abs(b1) + abs(b2)))
            if best_key is None or key > best_key:
                best, best_key = (0.0, b1, b2), key
    return np.asarray(best, dtype=np.float64), float(best_key[0])


def coarse_to_fine_bias(logits_by_bin: dict[str, torch.Tensor], labels_by_bin: dict[str, torch.Tensor]) -> tuple[np.ndarray, float]:
    """search_logit_bias on COARSE_GRID, then in steps of FINE_STEP within one coarse step of its best."""
    coarse, _ = search_logit_bias(logits_by_bin, labels_by_bin, COARSE_GRID)
    step = COARSE_GRID[1] - COARSE_GRID[0]
    offsets = np.round(np.arange(-step, step + 1e-9, FINE_STEP), 3)
    return search_logit_bias(logits_by_bin, labels_by_bin, coarse[1] + offsets, coarse[2] + offsets)


def fold_logit_bias(model: ERFNet, bias: Sequence[float]) -> ERFNet:
    """Add per-class offsets to the output layer's bias (in place; returns the model)."""
    b = torch.as_tensor(np.asarray(bias, dtype=np.float32))
    if b.shape != model.decoder.output_conv.bias.shape:
        raise ValueError(f"fold_logit_bias: bias has shape {tuple(b.shape)}, the output layer {tuple(model.decoder.output_conv.bias.shape)}")
    with torch.no_grad():
        model.decoder.output_conv.bias.add_(b)
    return model


def pool_logits(seg, samples, stride: int = 2) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """Logits and labels of every `stride`-th pixel (each axis) of (gsd_m, rgb, labels) samples,
    pooled per GSD bin; `seg` a Segmenter."""
    logits: dict[str, list[torch.Tensor]] = {}
    labels: dict[str, list[torch.Tensor]] = {}
    for gsd_m, rgb, lab in samples:
        out = seg.logits(rgb[None])[0, :, ::stride, ::stride]
        lab = torch.from_numpy(lab[::stride, ::stride].astype(np.int64))
        keep = lab != IGNORE
        key = gsd_bin(float(gsd_m))
        logits.setdefault(key, []).append(out.permute(1, 2, 0)[keep])
        labels.setdefault(key, []).append(lab[keep])
    return ({k: torch.cat(v) for k, v in logits.items()}, {k: torch.cat(v) for k, v in labels.items()})


def collect_logits(
    model: ERFNet, normalisation: dict, data_dir: Path, records: list[dict], stride: int = 2
) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """Logits and labels of every `stride`-th pixel (each axis) of the renders, pooled per GSD bin."""
    from perception.inference import Segmenter

    seg = Segmenter(model=model, normalisation=normalisation, jit=False)
    samples = ((float(rec["gsd_m"]), *load_pair(data_dir, rec)) for rec in records)
    return pool_logits(seg, samples, stride)


def calibrate(weights: Path, data_dir: Path, out: Path, stride: int = 2, val_dir: Path | None = None) -> dict:
    """Fit the offsets on data_dir's renders, write calibrated weights to `out`; returns the record.

    The metadata's validation scores describe the network before calibration; they move to
    `*_uncalibrated` keys, and with `val_dir` the calibrated network is scored afresh on those renders.
    """
    model, meta = load_weights(weights)
    if meta.get("logit_bias") is not None:
        raise ValueError(f"{weights} is already calibrated (metadata logit_bias {meta['logit_bias']['values']}); calibrate the uncalibrated weights")
    records = read_manifest(data_dir)
    if not records:
        raise ValueError(f"calibration data {data_dir}: the manifest lists no renders")
    fields = sorted(set(r["field"] for r in records))
    training = set(meta.get("training_fields", [])) | set(meta.get("validation_fields", []))
    overlap = sorted(set(fields) & training)
    if overlap:
        raise ValueError(f"calibration data {data_dir} uses {overlap}, which the weights were trained or validated on")
    logits, labels = collect_logits(model, meta["input_normalisation"], data_dir, records, stride)
    before, before_bins = binned_miou(logits, labels, (0.0, 0.0, 0.0))
    bias, after = coarse_to_fine_bias(logits, labels)
    _, after_bins = binned_miou(logits, labels, bias)
    summary = read_summary(data_dir)
    record = {
        "values": [round(float(v), 3) for v in bias],
        "fields": fields,
        "pairs": len(records),
        "renderer": summary.get("renderer"),
        "pixel_stride": stride,
        "objective": "mean over GSD bins of the pooled mIoU (soil, crop, weed)",
        "miou_before": {"mean": before, "per_gsd_bin": before_bins},
        "miou_after": {"mean": after, "per_gsd_bin": after_bins},
    }
    meta = dict(meta)
    meta["logit_bias"] = record
    fold_logit_bias(model, bias)
    for key in ("val_miou_per_gsd_bin", "val_scores"):
        if key in meta:
            meta[f"{key}_uncalibrated"] = meta.pop(key)
    if val_dir is not None:
        from perception.training.train import validate

        # "auto": measured on this machine (perception.precision), as a mission would run it
        scores = validate(model, meta["input_normalisation"], val_dir, read_manifest(val_dir), "auto")
        meta["val_scores"] = scores
        meta["val_miou_per_gsd_bin"] = {name: {b: s["miou"] for b, s in bins.items()} for name, bins in scores.items()}
        record["val_miou_per_gsd_bin"] = meta["val_miou_per_gsd_bin"]
    save_weights(model, out, meta)
    return record


def fit_per_gsd_bias(logits_by_bin: dict[str, torch.Tensor], labels_by_bin: dict[str, torch.Tensor]) -> dict[str, np.ndarray]:
    """coarse_to_fine_bias on each GSD bin alone: {bin: offsets (0, b_crop, b_weed)}."""
    if not logits_by_bin:
        raise ValueError("fit_per_gsd_bias: no calibration pixels")
    return {b: coarse_to_fine_bias({b: logits_by_bin[b]}, {b: labels_by_bin[b]})[0] for b in logits_by_bin}


def training_sources(meta: dict) -> list:
    """The sources a set of weights was trained on (the CIR or the RGB training fields, by its bands),
    checked against its metadata's training_fields: per-GSD offsets are fitted on nothing else."""
    from perception.training.dataset import default_sources, weedmap_sources
    from perception.weights import weights_bands
    from sim.core.field import CIR_BANDS

    sources = weedmap_sources("train") if weights_bands(meta) == CIR_BANDS else default_sources("train")
    trained = set(meta.get("training_fields", []))
    # the shipped RGB metadata names procedural fields without their preset ("synthetic:101:30x20")
    unknown = [s.name for s in sources if s.name not in trained and s.name.rsplit(":", 1)[0] not in trained]
    if unknown:
        raise ValueError(f"training fields {unknown} are not among the weights' training_fields {sorted(trained)}")
    return sources


def calibrate_per_gsd(weights: Path, out: Path, gsds_m: Sequence[float], per_bin: int = 12, stride: int = 2,
                      seed: int = 0, renderer: str = "auto") -> dict:
    """Fit per-GSD-bin offsets (perception.gsd_bias) on renders of the weights' own training fields
    at `gsds_m`, and write the weights with the record in their metadata to `out`; returns the record.

    The offsets come on top of the weights' folded logit_bias, if any; the network is unchanged.
    """
    from perception.inference import Segmenter
    from perception.training.evaluate import render_heldout
    from perception.training.gsd_bias import METADATA_KEY

    model, meta = load_weights(weights)
    if meta.get(METADATA_KEY) is not None:
        raise ValueError(f"{weights} already has {METADATA_KEY}; fit on the weights without it")
    if per_bin < 1:
        raise ValueError(f"per_bin must be >= 1, got {per_bin}")
    sources = training_sources(meta)
    seg = Segmenter(model=model, normalisation=meta["input_normalisation"], jit=False)
    samples = ((g, rgb, lab) for _, g, rgb, lab in render_heldout(per_bin, seed, renderer=renderer, sources=sources,
                                                                    gsds_m=tuple(gsds_m)))
    logits, labels = pool_logits(seg, samples, stride)
    zero = (0.0,) * int(model.num_classes)
    biases = fit_per_gsd_bias(logits, labels)
    record = {
        "values": {b: [round(float(v), 3) for v in biases[b]] for b in sorted(biases, key=float)},
        "fields": [s.name for s in sources],
        "renders_per_bin_and_field": per_bin,
        "pixel_stride": stride,
        "seed": seed,
        "objective": "pooled mIoU (soil, crop, weed) of each GSD bin alone, on the training fields",
        "applied": "added to the logits on top of logit_bias (already folded); a capture uses its own bin or the nearest fitted one",
        "miou_before": {b: binned_miou({b: logits[b]}, {b: labels[b]}, zero)[0] for b in biases},
        "miou_after": {b: binned_miou({b: logits[b]}, {b: labels[b]}, biases[b])[0] for b in biases},
    }
    meta = dict(meta)
    meta[METADATA_KEY] = record
    save_weights(model, out, meta)
    return record
