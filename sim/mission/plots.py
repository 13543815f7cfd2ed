"""Mission figures: the flown 3D path with its capture points, and the fused map beside the truth."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from sim.core.classes import CROP, IGNORE, LABEL_COLOURS, SOIL, UNOBSERVED, WEED, colourise  # noqa: E402
from sim.core.io import atomic_path  # noqa: E402


def plot_trajectory(
    path: str | Path,
    positions: np.ndarray,
    captures_xyz: np.ndarray,
    capture_gsd_cm: np.ndarray,
    field_size_m: tuple[float, float],
    title: str,
) -> None:
    """3D flown path (telemetry positions, N x 3) with capture points coloured by GSD."""
    fig = plt.figure(figsize=(9, 6.5), dpi=110)
    ax = fig.add_subplot(111, projection="3d")
    if len(positions):
        ax.plot(positions[:, 0], positions[:, 1], positions[:, 2], color="0.35", lw=0.8, label="flown path")
    if len(captures_xyz):
        sc = ax.scatter(
            captures_xyz[:, 0], captures_xyz[:, 1], captures_xyz[:, 2], c=capture_gsd_cm, cmap="viridis_r",
            s=18, depthshade=False, label="captures",
        )
        fig.colorbar(sc, ax=ax, shrink=0.6, pad=0.08, label="GSD (cm/px)")
    w, h = field_size_m
    ax.plot([0, w, w, 0, 0], [0, 0, h, h, 0], [0, 0, 0, 0, 0], color="tab:brown", lw=1.2, label="field")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_zlabel("altitude (m)")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    save_figure(fig, path)


def plot_map(path: str | Path, predicted: np.ndarray, truth: np.ndarray, title: str,
             field_size_m: tuple[float, float]) -> None:
    """Fused label map beside the ground truth, axes in metres, with the class legend (never
    observed: dark grey; no data, outside the surveyed field: light grey)."""
    w, h = field_size_m
    aspect = w / max(h, 1e-9)
    fig, axes = plt.subplots(1, 2, figsize=(2 * 4.5 * min(max(aspect, 0.6), 2.5), 5.4), dpi=110)
    for ax, labels, name in zip(axes, (predicted, truth), ("fused map", "ground truth")):
        ax.imshow(colourise(labels), interpolation="nearest", extent=(0.0, w, 0.0, h))
        ax.set_title(name)
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)")
    handles = class_legend_handles()
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=9, frameon=False)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    save_figure(fig, path, tight=False)


def class_legend_handles() -> list[Patch]:
    """Legend entries of a label map: the three classes, never observed and no data."""
    names = {SOIL: "soil", CROP: "crop", WEED: "weed", UNOBSERVED: "never observed", IGNORE: "no data"}
    return [Patch(facecolor=LABEL_COLOURS[k] / 255.0, edgecolor="0.3", label=v) for k, v in names.items()]


def save_figure(fig: plt.Figure, path: str | Path, tight: bool = True, **savefig_kwargs) -> None:
    """Write the figure atomically (format from the suffix, png without one) and close it."""
    if tight:
        fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=Path(path).suffix.lstrip(".") or "png", **savefig_kwargs)
    plt.close(fig)
