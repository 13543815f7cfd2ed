"""`python -m sim train`: train ERFNet on rendered pairs (see perception.training.dataset).

- Loss: cross-entropy with class weights from the training label frequencies (ENet's
  w_c = 1 / ln(1.02 + p_c), which bounds the weights of rare classes), optionally raised to a
  power (--class-weight-power 0.5 softens them), IGNORE (255) skipped.
- --weed-focus F places a fraction F of the crops on a weed pixel, so the rare, small class is
  seen often without a heavier loss weight.
- --init-weights starts a further stage from earlier weights (fresh optimiser and schedule);
  the metadata lists the earlier stages under "lineage" and sums their steps and time.
- Adam, learning rate with a polynomial decay (power 0.9) over the run's progress, where
  progress = max(epochs done / epochs, time used / time budget), so a time-limited run still
  ends on a small learning rate.
- Augmentation: random crops, flips, 90-degree rotations, colour jitter, blur, noise.
- bf16 autocast on CPUs with native bf16 (AMX / AVX512-BF16); fp32 otherwise or with --precision fp32.
- Checkpoints (model, optimiser, step, history) every N steps and at the end; --resume continues.
- Validation mIoU per GSD bin on a held-out render set (--val, from
  `python -m sim train-data --split val`).
- Writes the weights and their metadata atomically (perception.weights.save_weights).
"""
from __future__ import annotations

import copy
import math
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader, Dataset

from perception.erfnet import ERFNet, count_parameters
from perception.inference import Segmenter, resolve_precision
from perception.training.dataset import load_pair, read_manifest, read_summary
from perception.training.evaluate import score_samples
from perception.weights import load_weights, save_weights, weights_bands
from sim.core.classes import IGNORE, WEED
from sim.core.field import RGB_BANDS
from sim.core.io import atomic_path


def enet_class_weights(counts: np.ndarray, c: float = 1.02) -> np.ndarray:
    """ENet class weights w = 1 / ln(c + p) from per-class pixel counts (IGNORE excluded)."""
    counts = np.asarray(counts, dtype=np.float64)
    if counts.ndim != 1 or counts.sum() <= 0:
        raise ValueError(f"class counts must be a non-empty 1-D array with a positive sum, got {counts}")
    p = counts / counts.sum()
    return 1.0 / np.log(c + p)


def measure_normalisation(data_dir: Path, records: list[dict], n: int = 200, seed: int = 0) -> dict:
    """Per-channel mean / std (RGB in [0, 1]) over up to n training images."""
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(records), size=min(n, len(records)), replace=False)
    s = np.zeros(3)
    s2 = np.zeros(3)
    count = 0
    for i in pick:
        rgb, _ = load_pair(data_dir, records[int(i)])
        x = rgb.reshape(-1, 3).astype(np.float64) / 255.0
        s += x.sum(0)
        s2 += (x * x).sum(0)
        count += x.shape[0]
    mean = s / count
    std = np.sqrt(np.maximum(s2 / count - mean * mean, 1e-8))
    return {"mean": [round(float(v), 5) for v in mean], "std": [round(float(v), 5) for v in std]}


def data_bands(data_dir: Path | None) -> list[str]:
    """The channel names of a render folder's images (dataset.json 'bands'; RGB when not recorded)."""
    return list(read_summary(data_dir).get("bands") or RGB_BANDS)


def label_counts(data_dir: Path, records: list[dict]) -> np.ndarray:
    """Soil / crop / weed pixel counts: from dataset.json when present, else counted."""
    lc = read_summary(data_dir).get("label_counts")
    if lc:
        return np.array([lc["soil"], lc["crop"], lc["weed"]], dtype=np.float64)
    counts = np.zeros(256, dtype=np.int64)
    for rec in records:
        _, lab = load_pair(data_dir, rec)
        counts += np.bincount(lab.ravel(), minlength=256)
    return counts[:3].astype(np.float64)


# ---------------------------------------------------------------- augmentation (numpy / cv2)


def random_crop(
    rgb: np.ndarray, labels: np.ndarray, size: int, rng: np.random.Generator, focus_class: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """A size x size crop (padded with IGNORE labels when the image is smaller).

    With focus_class, the crop is placed so that it contains a random pixel of that class (when
    the image has one): rare small objects (weeds) are then seen far more often than uniform
    crops would show them, without reweighting their loss further.
    """
    h, w = labels.shape
    if h < size or w < size:
        ph, pw = max(0, size - h), max(0, size - w)
        rgb = cv2.copyMakeBorder(rgb, 0, ph, 0, pw, cv2.BORDER_REFLECT)
        labels = cv2.copyMakeBorder(labels, 0, ph, 0, pw, cv2.BORDER_CONSTANT, value=IGNORE)
        h, w = labels.shape
    y_lo, y_hi, x_lo, x_hi = 0, h - size, 0, w - size
    if focus_class is not None:
        hits = np.flatnonzero(labels.ravel() == focus_class)
        if len(hits):
            py, px = divmod(int(hits[int(rng.integers(0, len(hits)))]), w)
            y_lo, y_hi = max(0, py - size + 1), min(h - size, py)
            x_lo, x_hi = max(0, px - size + 1), min(w - size, px)
    y = int(rng.integers(y_lo, y_hi + 1))
    x = int(rng.integers(x_lo, x_hi + 1))
    return rgb[y : y + size, x : x + size], labels[y : y + size, x : x + size]


def augment(rgb: np.ndarray, labels: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Flips, 90-degree rotations (square crops), mild colour jitter, blur and noise."""
    if rng.random() < 0.5:
        rgb, labels = rgb[:, ::-1], labels[:, ::-1]
    if rng.random() < 0.5:
        rgb, labels = rgb[::-1], labels[::-1]
    if rgb.shape[0] == rgb.shape[1]:
        k = int(rng.integers(0, 4))
        rgb, labels = np.rot90(rgb, k), np.rot90(labels, k)
    x = np.ascontiguousarray(rgb).astype(np.float32)
    # colour jitter: brightness, contrast, saturation, small per-channel gain (white balance)
    brightness = rng.uniform(0.8, 1.2)
    contrast = rng.uniform(0.8, 1.2)
    saturation = rng.uniform(0.8, 1.2)
    gains = rng.uniform(0.95, 1.05, size=3).astype(np.float32)
    mean = x.mean()
    x = (x - mean) * contrast + mean
    grey = x.mean(axis=2, keepdims=True)
    x = (x - grey) * saturation + grey
    x = x * (brightness * gains)
    if rng.random() < 0.3:
        sigma = rng.uniform(0.3, 1.2)
        x = cv2.GaussianBlur(x, (0, 0), sigma)
    if rng.random() < 0.3:
        x = x + rng.normal(0.0, rng.uniform(2.0, 8.0), size=x.shape).astype(np.float32)
    return np.clip(x, 0, 255).astype(np.uint8), np.ascontiguousarray(labels)


class CropDataset(Dataset):
    """One random augmented crop per manifest record per epoch."""

    def __init__(
        self, data_dir: Path, records: list[dict], crop: int, mean, std, seed: int = 0, weed_focus: float = 0.0
    ) -> None:
        self.data_dir = data_dir
        self.weed_focus = weed_focus
        self.records = records
        self.crop = crop
        self.mean = np.asarray(mean, dtype=np.float32)
        self.std = np.asarray(std, dtype=np.float32)
        self.seed = seed
        self.epoch = 0

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        rng = np.random.default_rng((self.seed, self.epoch, i))
        rgb, labels = load_pair(self.data_dir, self.records[i])
        focus = WEED if rng.random() < self.weed_focus else None
        rgb, labels = random_crop(rgb, labels, self.crop, rng, focus_class=focus)
        rgb, labels = augment(rgb, labels, rng)
        x = (rgb.astype(np.float32) / 255.0 - self.mean) / self.std
        return torch.from_numpy(x.transpose(2, 0, 1).copy()), torch.from_numpy(labels.astype(np.int64))


# ---------------------------------------------------------------- validation


def validate(model: ERFNet, norm: dict, val_dir: Path | None, val_records: list[dict], precision: str) -> dict:
    """Scores per field and GSD bin of the current weights on the validation renders."""
    if val_dir is None or not val_records:
        return {}
    net = copy.deepcopy(model).eval()
    # eager (jit=False): tracing per validation costs more than it saves on ~100 images
    seg = Segmenter(model=net, normalisation=norm, precision=precision, threads=torch.get_num_threads(), jit=False)

    def samples():
        for rec in val_records:
            rgb, labels = load_pair(val_dir, rec)
            yield rec["field"], float(rec["gsd_m"]), rgb, labels

    return score_samples(seg.segment, samples())


def summary_line(scores: dict) -> str:
    parts = []
    for name, bins in scores.items():
        short = name.split(":")[0] + (":" + name.split(":")[1] if ":" in name else "")
        parts.append(short + " " + " ".join(f"{b}:{s['miou']:.3f}" for b, s in bins.items()))
    return " | ".join(parts)


# ---------------------------------------------------------------- checkpoints


def save_checkpoint(path: Path, state: dict) -> None:
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


def load_checkpoint(path: Path) -> dict:
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} not found (nothing to --resume)")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise ValueError(f"checkpoint {path} is corrupt: {exc}") from exc


def _stage_summary(meta: dict, path: Path) -> dict:
    """What an earlier training stage contributed, for the lineage of weights trained on top of it."""
    return {
        "weights": path.name, "steps": int(meta.get("steps", 0)), "epochs": meta.get("epochs"),
        "train_wall_s": float(meta.get("train_wall_s", 0.0)), "lr": meta.get("lr"),
        "class_weights": meta.get("class_weights"), "weed_focus": meta.get("weed_focus", 0.0),
        "training_pairs": meta.get("training_pairs"),
    }


def poly_lr(base: float, progress: float, power: float = 0.9, floor: float = 0.01) -> float:
    """Polynomial decay from base to floor * base as progress goes 0 -> 1."""
    progress = min(max(progress, 0.0), 1.0)
    return base * max(floor, (1.0 - progress) ** power)


# ---------------------------------------------------------------- training loop


def train(args) -> dict:
    """Train (or fine-tune, or resume) ERFNet; writes args.out with its metadata and returns the metadata.

    args: the options of ``python -m sim train`` (sim.cli.train_net.parse_args), any object with
    those attributes.
    """
    started = time.perf_counter()
    torch.manual_seed(args.seed)
    threads = args.threads or (os.cpu_count() or 1)
    torch.set_num_threads(threads)
    precision = resolve_precision(args.precision)
    records = read_manifest(args.data)
    val_records = read_manifest(args.val) if args.val is not None else []
    if args.val is not None and data_bands(args.val) != data_bands(args.data):
        raise ValueError(f"--val {args.val}: bands {data_bands(args.val)} differ from the training data's {data_bands(args.data)}")

    model = ERFNet()
    lineage: list[dict] = []
    if args.init_weights is not None:
        init_model, init_meta = load_weights(args.init_weights)
        model.load_state_dict(init_model.state_dict())
        lineage = list(init_meta.get("lineage", [])) + [_stage_summary(init_meta, args.init_weights)]
    model = model.to(memory_format=torch.channels_last)
    opt = torch.optim.Adam(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    if args.resume:
        ckpt = load_checkpoint(args.checkpoint)
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        step, epoch, prior_s = int(ckpt["step"]), int(ckpt["epoch"]), float(ckpt["elapsed_s"])
        norm, class_w = ckpt["normalisation"], torch.tensor(ckpt["class_weights"], dtype=torch.float32)
        history = list(ckpt["history"])
        lineage = list(ckpt.get("lineage", []))
        # a resumed run keeps the sampling and loss options it started with
        args.weed_focus = float(ckpt.get("weed_focus", args.weed_focus))
        args.class_weight_power = float(ckpt.get("class_weight_power", args.class_weight_power))
        budget_s = float(ckpt["budget_s"]) if args.time_budget_min is None else prior_s + 60.0 * args.time_budget_min
        start_batch = int(ckpt.get("batch_in_epoch", 0))
    else:
        step, epoch, prior_s, start_batch = 0, 0, 0.0, 0
        # weights trained further keep the input normalisation they were trained with, unless the
        # data has other bands (RGB weights fine-tuned on CIR renders measure their own)
        same_bands = args.init_weights is not None and list(weights_bands(init_meta)) == data_bands(args.data)
        norm = init_meta["input_normalisation"] if same_bands else measure_normalisation(args.data, records, seed=args.seed)
        counts = label_counts(args.data, records)
        class_w = torch.tensor(enet_class_weights(counts) ** args.class_weight_power, dtype=torch.float32)
        history = []
        budget_s = math.inf if args.time_budget_min is None else 60.0 * args.time_budget_min
    print(f"train: {len(records)} pairs, val {len(val_records)}, precision {precision}, threads {threads}, "
          f"class weights {[round(float(v), 3) for v in class_w]}, norm {norm}", file=sys.stderr)

    ds = CropDataset(args.data, records, args.crop, norm["mean"], norm["std"], seed=args.seed, weed_focus=args.weed_focus)
    steps_per_epoch = len(ds) // args.batch_size
    if steps_per_epoch < 1:
        raise ValueError(f"--batch-size {args.batch_size} is larger than the dataset ({len(ds)} pairs)")
    reserve_s = 90.0 if val_records else 20.0  # final validation + save
    from tqdm import tqdm

    def state(batch_in_epoch: int) -> dict:
        return {
            "model": model.state_dict(), "optimizer": opt.state_dict(), "step": step, "epoch": epoch,
            "batch_in_epoch": batch_in_epoch, "elapsed_s": prior_s + time.perf_counter() - started,
            "budget_s": budget_s, "normalisation": norm, "class_weights": class_w.tolist(), "history": history,
            "lineage": lineage, "weed_focus": args.weed_focus, "class_weight_power": args.class_weight_power,
        }

    def elapsed() -> float:
        return prior_s + time.perf_counter() - started

    stop = False
    last_loss = float("nan")
    bar = tqdm(total=args.epochs * steps_per_epoch, initial=step, desc="train", file=sys.stderr, mininterval=5.0)
    while epoch < args.epochs and not stop:
        ds.epoch = epoch
        gen = torch.Generator().manual_seed(args.seed * 1000 + epoch)
        loader = DataLoader(ds, batch_size=args.batch_size, shuffle=True, drop_last=True, generator=gen,
                            num_workers=args.workers, persistent_workers=False)
        model.train()
        for bi, (x, y) in enumerate(loader):
            if bi < start_batch:
                continue
            progress = max((epoch * steps_per_epoch + bi) / (args.epochs * steps_per_epoch), elapsed() / budget_s)
            lr = poly_lr(args.lr, progress)
            for g in opt.param_groups:
                g["lr"] = lr
            x = x.contiguous(memory_format=torch.channels_last)
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=(precision == "bf16")):
                logits = model(x)
            loss = F.cross_entropy(logits.float(), y, weight=class_w, ignore_index=IGNORE)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            step += 1
            last_loss = float(loss.detach())
            bar.update(1)
            bar.set_postfix(loss=f"{last_loss:.3f}", lr=f"{lr:.2e}", ep=epoch)
            if step % args.checkpoint_every == 0:
                save_checkpoint(args.checkpoint, state(bi + 1))
            if args.val_every and step % args.val_every == 0 and val_records:
                scores = validate(model, norm, args.val, val_records, precision)
                history.append({"step": step, "epoch": epoch, "elapsed_s": round(elapsed(), 1), "loss": last_loss, "val": scores})
                print(f"\nstep {step} val mIoU {summary_line(scores)}", file=sys.stderr)
                model.train()
            if elapsed() > budget_s - reserve_s or (args.max_steps is not None and step >= args.max_steps):
                stop = True
                start_batch = bi + 1
                break
        if not stop:
            epoch += 1
            start_batch = 0
    bar.close()
    epochs_done = epoch + (start_batch / steps_per_epoch if stop else 0.0)
    save_checkpoint(args.checkpoint, state(start_batch if stop else 0))
    final = validate(model, norm, args.val, val_records, precision) if val_records else {}
    history.append({"step": step, "epoch": epoch, "elapsed_s": round(elapsed(), 1), "loss": last_loss, "val": final})
    summary, val_summary = read_summary(args.data), read_summary(args.val)
    meta = {
        "architecture": "ERFNet (Romera et al. 2017), 3 classes",
        "classes": {"0": "soil", "1": "crop", "2": "weed"},
        "input_normalisation": norm,
        "bands": data_bands(args.data),
        "input_note": "image uint8 / 255 (channels in the order of 'bands'), then (x - mean) / std per channel",
        "training_fields": sorted(set(r["field"] for r in records)),
        "training_pairs": len(records),
        "training_gsd_range_m": summary.get("gsd_range_m"),
        "training_renderer": summary.get("renderer"),
        "validation_fields": sorted(set(r["field"] for r in val_records)),
        "validation_pairs": len(val_records),
        "validation_renderer": val_summary.get("renderer"),
        "epochs": round(epochs_done, 3),
        "steps": step,
        "batch_size": args.batch_size,
        "crop_px": args.crop,
        "lr": args.lr,
        "precision": precision,
        "class_weights": [float(v) for v in class_w],
        "class_weight_power": args.class_weight_power,
        "weed_focus": args.weed_focus,
        "lineage": lineage,
        "steps_total": step + sum(int(st["steps"]) for st in lineage),
        "train_wall_s_total": round(elapsed() + sum(float(st["train_wall_s"]) for st in lineage), 1),
        "train_wall_s": round(elapsed(), 1),
        "final_loss": last_loss,
        "val_miou_per_gsd_bin": {name: {b: s["miou"] for b, s in bins.items()} for name, bins in final.items()},
        "val_scores": final,
        "val_history": [{"step": h["step"], "elapsed_s": h["elapsed_s"], "loss": h["loss"],
                         "miou": {n: {b: s["miou"] for b, s in bins.items()} for n, bins in h["val"].items()}}
                        for h in history],
    }
    save_weights(model.to(memory_format=torch.contiguous_format), args.out, meta)
    print(f"saved {args.out} ({count_parameters(model)} parameters, {step} steps, {epochs_done:.2f} epochs)", file=sys.stderr)
    return meta
