"""Does a closer look see more? Per-GSD scores and label flips of the same ground seen at several GSDs.

Why (issue 24): a descent only pays if the finer image is segmented better. For each field the
camera is placed at random ground positions and yaws, and every position is rendered at every
GSD of a list (same optical centre and yaw, only the altitude changes), so all GSDs see the same
ground. Two views:
- per GSD bin: IoU per class, mIoU, and the confusion matrix (rows truth, columns prediction,
  each row normalised to 1) pooled over the bin's images (perception.training.evaluate);
- paired: each coarser image's labels are resampled (nearest) onto the finest image's pixel grid,
  the part of the ground both see, and compared there with the finest image's labels: the share
  of labelled pixels whose label differs, by direction (truth class, label coarse -> label fine).

"Fixed" flips are coarse wrong and fine right; "broken" flips coarse right and fine wrong.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from perception.training.evaluate import ScoreAccumulator
from sim.core.classes import CLASS_NAMES, IGNORE

Segment = Callable[[list[np.ndarray], float], list[np.ndarray]]
"""(images all taken at one GSD, that GSD in m/px) -> their labels."""


# --------------------------------------------------------------------------------------------
# pure arithmetic


def row_normalised(conf: np.ndarray, num_classes: int = 3) -> np.ndarray:
    """C x C confusion with each row (truth) divided by its total, prediction columns 0..C-1.

    `conf` may carry the 'other' prediction column of perception.metrics.confusion_matrix; it
    counts in the row total, so a row sums to 1 minus its share of such predictions. A row with
    no pixels is NaN.
    """
    conf = np.asarray(conf, dtype=np.float64)
    if conf.ndim != 2 or conf.shape[0] != num_classes or conf.shape[1] < num_classes:
        raise ValueError(f"conf must be {num_classes} x >= {num_classes}, got shape {conf.shape}")
    total = conf.sum(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, conf[:, :num_classes] / np.where(total > 0, total, 1.0), np.nan)


def fine_to_coarse(fine_image_to_field: np.ndarray, coarse_image_to_field: np.ndarray) -> np.ndarray:
    """3x3 map from the fine image's pixel coordinates to the coarse image's (continuous convention)."""
    return np.linalg.inv(np.asarray(coarse_image_to_field, np.float64)) @ np.asarray(fine_image_to_field, np.float64)


def resample_labels(src: np.ndarray, dst_to_src: np.ndarray, shape: tuple[int, int], fill: int = IGNORE) -> np.ndarray:
    """Labels of `src` at the centres of a `shape` (H, W) pixel grid mapped into src by the 3x3
    `dst_to_src` (nearest pixel, continuous convention: pixel i covers [i, i + 1)); `fill` outside."""
    src = np.asarray(src)
    h, w = shape
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float64) + 0.5, np.arange(h, dtype=np.float64) + 0.5)
    m = np.asarray(dst_to_src, np.float64)
    x = m[0, 0] * uu + m[0, 1] * vv + m[0, 2]
    y = m[1, 0] * uu + m[1, 1] * vv + m[1, 2]
    s = m[2, 0] * uu + m[2, 1] * vv + m[2, 2]
    col, row = np.floor(x / s).astype(np.int64), np.floor(y / s).astype(np.int64)
    inside = (col >= 0) & (col < src.shape[1]) & (row >= 0) & (row < src.shape[0])
    out = np.full((h, w), fill, dtype=src.dtype)
    out[inside] = src[row[inside], col[inside]]
    return out


def flip_counts(truth: np.ndarray, coarse: np.ndarray, fine: np.ndarray, num_classes: int = 3) -> np.ndarray:
    """C x C x C counts [truth, label coarse, label fine] over pixels with a truth class and both labels in 0..C-1."""
    truth, coarse, fine = (np.asarray(a).ravel().astype(np.int64) for a in (truth, coarse, fine))
    if not (truth.shape == coarse.shape == fine.shape):
        raise ValueError(f"flip_counts: shapes differ: truth {truth.shape}, coarse {coarse.shape}, fine {fine.shape}")
    c = num_classes
    keep = (truth >= 0) & (truth < c) & (coarse >= 0) & (coarse < c) & (fine >= 0) & (fine < c)
    idx = (truth[keep] * c + coarse[keep]) * c + fine[keep]
    return np.bincount(idx, minlength=c ** 3).reshape(c, c, c)


def flip_summary(counts: np.ndarray) -> dict:
    """Shares of the compared pixels: flipped, fixed (coarse wrong, fine right), broken (coarse right,
    fine wrong), and every direction (truth, coarse -> fine) with coarse != fine, largest first."""
    counts = np.asarray(counts, dtype=np.int64)
    c = counts.shape[0]
    if counts.shape != (c, c, c):
        raise ValueError(f"flip_summary: counts must be C x C x C, got {counts.shape}")
    total = int(counts.sum())
    t, a, b = np.meshgrid(np.arange(c), np.arange(c), np.arange(c), indexing="ij")
    share = (lambda m: float(counts[m].sum()) / total) if total else (lambda m: float("nan"))
    directions = [
        {"truth": CLASS_NAMES.get(int(ti), str(ti)), "coarse": CLASS_NAMES.get(int(ai), str(ai)),
         "fine": CLASS_NAMES.get(int(bi), str(bi)), "share": float(counts[ti, ai, bi]) / total if total else float("nan"),
         "share_of_truth_class": (float(counts[ti, ai, bi]) / float(counts[ti].sum())) if counts[ti].sum() else float("nan")}
        for ti, ai, bi in zip(t.ravel(), a.ravel(), b.ravel()) if ai != bi and counts[ti, ai, bi] > 0
    ]
    directions.sort(key=lambda d: -d["share"])
    return {"pixels": total, "flipped": share(a != b), "fixed": share((a != t) & (b == t)),
            "broken": share((a == t) & (b != t)), "directions": directions}


# --------------------------------------------------------------------------------------------
# renders


@dataclass(frozen=True)
class PairedShot:
    """One ground position rendered at one GSD: image, truth (IGNORE outside the region), homography."""

    gsd_m: float
    rgb: np.ndarray
    labels: np.ndarray
    image_to_field: np.ndarray


def paired_poses(field, region, camera, gsds_m: Sequence[float], n: int, rng: np.random.Generator,
                 min_labelled: float = 0.0, tries: int = 50) -> list:
    """`n` poses (x, y, yaw of the coarsest GSD's pose) whose footprint at every GSD shows at least
    `min_labelled` labelled ground (the last draw is kept after `tries`)."""
    from perception.training.dataset import labelled_fraction, sample_pose
    from sim.core.pose import Pose

    coarsest = max(gsds_m)
    poses = []
    for _ in range(n):
        for _ in range(tries):
            p = sample_pose(rng, camera, region, coarsest)
            ok = min_labelled <= 0 or all(
                labelled_fraction(field, camera, Pose(p.x, p.y, camera.altitude_for_gsd(g), p.yaw)) >= min_labelled
                for g in gsds_m)
            if ok:
                break
        poses.append(p)
    return poses


def render_paired(world, field, region, camera, poses, gsds_m: Sequence[float]) -> list[dict[float, PairedShot]]:
    """Per pose, {gsd: PairedShot} at every GSD (same x, y, yaw; altitude for the GSD)."""
    from perception.training.dataset import labels_in_region
    from sim.core.pose import Pose

    out = []
    for p in poses:
        shots = {}
        for g in gsds_m:
            cap = world.capture(camera, Pose(p.x, p.y, camera.altitude_for_gsd(g), p.yaw))
            shots[g] = PairedShot(float(cap.gsd_m), cap.rgb, labels_in_region(cap, field, region), cap.image_to_field)
        out.append(shots)
    return out


# --------------------------------------------------------------------------------------------
# the diagnosis


def predict_paired(segment: Segment, shots: list[dict[float, PairedShot]], batch: int = 4) -> list[dict[float, np.ndarray]]:
    """Labels of every shot, segmented in batches of one GSD."""
    preds: list[dict[float, np.ndarray]] = [{} for _ in shots]
    for g in shots[0] if shots else ():
        for i in range(0, len(shots), batch):
            chunk = list(range(i, min(i + batch, len(shots))))
            labels = segment([shots[j][g].rgb for j in chunk], shots[chunk[0]][g].gsd_m)
            for j, lab in zip(chunk, labels):
                preds[j][g] = lab
    return preds


def paired_on_fine_grid(coarse: PairedShot, coarse_pred: np.ndarray, fine: PairedShot) -> np.ndarray:
    """The coarse shot's labels on the fine shot's pixel grid (IGNORE where the coarse image does not reach)."""
    return resample_labels(coarse_pred, fine_to_coarse(fine.image_to_field, coarse.image_to_field), fine.labels.shape)


def diagnose(name: str, shots: list[dict[float, PairedShot]], preds: list[dict[float, np.ndarray]]) -> dict:
    """Per-GSD-bin scores (+ row-normalised confusion) and flips of each coarser GSD against the finest."""
    acc = ScoreAccumulator()
    for s, p in zip(shots, preds):
        for g, shot in s.items():
            acc.add(name, shot.gsd_m, shot.labels, p[g])
    scores = acc.result().get(name, {})
    for b in scores.values():
        b["confusion_row_normalised"] = row_normalised(np.asarray(b["confusion"])).tolist()
    gsds = sorted(shots[0]) if shots else []
    flips: dict[str, dict] = {}
    per_position: dict[str, list[np.ndarray]] = {}
    if gsds:
        fine_g = gsds[0]
        for g in gsds[1:]:
            counts = np.zeros((3, 3, 3), np.int64)
            for s, p in zip(shots, preds):
                c = flip_counts(s[fine_g].labels, paired_on_fine_grid(s[g], p[g], s[fine_g]), p[fine_g])
                counts += c
                per_position.setdefault(f"{g * 100:g}", []).append(c)
            key = f"{g * 100:g}->{fine_g * 100:g}"
            flips[key] = flip_summary(counts)
            flips[key]["counts"] = counts.tolist()
    return {"scores": scores, "flips": flips, "_per_position": per_position}


def pick_examples(per_position: list[np.ndarray], truth: int, coarse: int, fine: int, k: int = 2) -> list[int]:
    """Indices of the `k` positions with the most pixels of one flip direction (truth, coarse -> fine), most first."""
    n = np.array([int(c[truth, coarse, fine]) for c in per_position])
    order = [int(i) for i in np.argsort(-n, kind="stable") if n[i] > 0]
    return order[:k]


def scale_bar_px(gsd_m: float, width_px: int) -> tuple[float, int]:
    """(metres, pixels) of a round scale bar about a fifth of an image `width_px` wide at gsd_m."""
    if not (gsd_m > 0 and width_px > 0):
        raise ValueError(f"gsd_m and width_px must be > 0, got {gsd_m!r}, {width_px!r}")
    target = 0.2 * width_px * gsd_m
    metres = max(m for m in (0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0) if m <= max(target, 0.1))
    return metres, round(metres / gsd_m)


def flip_figure(path, examples: list[tuple[str, PairedShot, np.ndarray, PairedShot, np.ndarray]], bands: tuple[str, ...]) -> None:
    """Rows of (coarse image | fine image | labels coarse | labels fine | truth) on the fine grid, with a
    class legend and a metres scale bar; examples: (title, coarse shot, its labels, fine shot, its labels)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    from sim.core.classes import LABEL_COLOURS, colourise
    from sim.core.io import atomic_path

    rows = max(1, len(examples))
    fig, axes = plt.subplots(rows, 5, figsize=(18, 3.25 * rows + 0.6), squeeze=False)
    band_note = "/".join(bands)
    for r, (title, coarse, cpred, fine, fpred) in enumerate(examples):
        m = fine_to_coarse(fine.image_to_field, coarse.image_to_field)
        h, w = fine.labels.shape
        coarse_img = np.stack([resample_labels(coarse.rgb[..., k], m, (h, w), 0) for k in range(3)], axis=-1)
        on_grid = paired_on_fine_grid(coarse, cpred, fine)
        panels = [(coarse_img, f"image {coarse.gsd_m * 100:.1f} cm/px"), (fine.rgb, f"image {fine.gsd_m * 100:.1f} cm/px"),
                  (colourise(on_grid), f"labels at {coarse.gsd_m * 100:.1f} cm/px"),
                  (colourise(fpred), f"labels at {fine.gsd_m * 100:.1f} cm/px"), (colourise(fine.labels), "truth")]
        metres, px = scale_bar_px(fine.gsd_m, w)
        for c, (img, label) in enumerate(panels):
            ax = axes[r, c]
            ax.imshow(img, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(label, fontsize=9)
            if c == 0:
                ax.set_ylabel(title, fontsize=9)
            ax.plot([10, 10 + px], [h - 14, h - 14], color="white", lw=4, solid_capstyle="butt")
            ax.plot([10, 10 + px], [h - 14, h - 14], color="black", lw=1.5, solid_capstyle="butt")
            ax.text(10 + px / 2, h - 22, f"{metres:g} m", color="white", ha="center", va="bottom", fontsize=8,
                    bbox={"facecolor": "black", "alpha": 0.5, "pad": 1, "lw": 0})
    legend = [Patch(color=LABEL_COLOURS[k] / 255.0, label=CLASS_NAMES[k]) for k in sorted(CLASS_NAMES)]
    legend.append(Patch(color=LABEL_COLOURS[IGNORE] / 255.0, label="no data"))
    fig.legend(handles=legend, loc="lower center", ncol=len(legend), fontsize=9, frameon=False)
    fig.suptitle(f"Same ground, two GSDs (images {band_note}; coarse image and labels resampled onto the fine grid)",
                 fontsize=11)
    fig.tight_layout(rect=(0, 0.04, 1, 0.97))
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)


FLIP_NOTE = ("Flips on the common ground (share of all compared pixels; then, per truth class, the share of "
             "that class's pixels whose label goes coarse→fine as named):")
FLIP_HEADER = ("| coarse→fine cm/px | flipped | fixed | broken | weed: soil→weed | weed: weed→soil | weed: crop→weed "
               "| weed: weed→crop | crop: soil→crop | crop: crop→soil | crop: weed→crop | crop: crop→weed |")


def format_markdown(results: dict) -> str:
    """Markdown tables of a diagnosis: per GSD bin (mIoU, IoU, crop/weed confusion rows) and flips per field and variant."""
    lines = []
    for field, variants in results.items():
        for variant, res in variants.items():
            lines += [f"### {field} ({variant})", "",
                      "| GSD cm/px | mIoU | per-image mIoU | IoU soil | IoU crop | IoU weed | crop→soil | crop→crop | crop→weed | weed→soil | weed→crop | weed→weed | images |",
                      "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
            for b, s in res["scores"].items():
                n = s["confusion_row_normalised"]
                cells = [_f(s["miou"]), _f(s["miou_image_mean"])] + [_f(v) for v in s["iou"]]
                cells += [_f(n[1][k]) for k in range(3)] + [_f(n[2][k]) for k in range(3)]
                lines.append(f"| {b} | " + " | ".join(cells) + f" | {s['images']} |")
            lines += ["", FLIP_NOTE, "", FLIP_HEADER, "| --- " * 12 + "|"]
            for key, f in res["flips"].items():
                c = np.asarray(f["counts"], dtype=np.float64)
                of = (lambda t, a, b, c=c: c[t, a, b] / c[t].sum() if c[t].sum() else float("nan"))
                dirs = [of(2, 0, 2), of(2, 2, 0), of(2, 1, 2), of(2, 2, 1), of(1, 0, 1), of(1, 1, 0), of(1, 2, 1), of(1, 1, 2)]
                lines.append(f"| {key} | {_pct(f['flipped'])} | {_pct(f['fixed'])} | {_pct(f['broken'])} | "
                             + " | ".join(_pct(v) for v in dirs) + " |")
            lines.append("")
    return "\n".join(lines)


def format_comparison(results: dict, base: str = "base", other: str = "gsd-calibrated") -> str:
    """Markdown table of mIoU and weed IoU per field and GSD bin, `base` against `other`, where both were scored."""
    lines = ["| field | GSD cm/px | mIoU " + base + " | mIoU " + other + " | Δ | weed IoU " + base + " | weed IoU " + other + " | Δ |",
             "| --- " * 8 + "|"]
    for field, variants in results.items():
        if base not in variants or other not in variants:
            continue
        for b, s0 in variants[base]["scores"].items():
            s1 = variants[other]["scores"].get(b)
            if s1 is None:
                continue
            m0, m1, w0, w1 = s0["miou"], s1["miou"], s0["iou"][2], s1["iou"][2]
            lines.append(f"| {field} | {b} | {_f(m0)} | {_f(m1)} | {_d(m0, m1)} | {_f(w0)} | {_f(w1)} | {_d(w0, w1)} |")
    return "\n".join(lines) if len(lines) > 2 else ""


def _d(a, b) -> str:
    return "-" if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)) else f"{b - a:+.3f}"


def _f(v) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.3f}"


def _pct(v) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{100 * v:.2f} %"
