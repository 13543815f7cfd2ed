"""The paper's figures from an experiment's runs (PNG, written atomically).

- fig_miou_time.png (Fig. 4): the objective (field mIoU by default) against mission time, the lawnmower curve as a line
  through its GSDs and every other strategy as a marker with its seed spread as error bars, per
  test field and averaged over them; one row per vehicle.
- fig_paths.png (Fig. 5): the flown 3D paths of lawnmower 1.0 and 3.0, non-adaptive and adaptive
  on one field.
- fig_gsd.png (Fig. 6): per-image mIoU against GSD, mean and standard deviation, adaptive
  against non-adaptive.
- fig_masks.png (Fig. 7): the ground truth beside the fused maps of the same strategies.
"""
from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sim.core.classes import colourise  # noqa: E402
from sim.experiments.rows import RunRow  # noqa: E402
from sim.core.objective import OBJECTIVE_NAMES  # noqa: E402
from sim.experiments.summary import (  # noqa: E402
    Point,
    average_over_fields,
    grid_label,
    lawnmower_curve,
    objective_of,
    points_by_field,
)
from sim.mission.observers import MissionFigures, TelemetryFiles  # noqa: E402
from sim.mission.output_set import OutputSet  # noqa: E402
from sim.mission.plots import class_legend_handles, save_figure  # noqa: E402

PATH_RUNS = ("lawnmower-1", "lawnmower-3", "non-adaptive", "adaptive")
MARKERS = "osD^v<>pP*Xh"


def _plot_curve(ax, pts: list[Point], title: str, objective: str) -> None:
    curve = lawnmower_curve(pts)
    if curve:
        ax.errorbar([p.time_s for p in curve], [p.score for p in curve], xerr=[p.time_std for p in curve],
                    yerr=[p.score_std for p in curve], color="0.25", marker="o", ms=4, lw=1.4, capsize=2,
                    label="lawnmower")
        for p in curve:
            ax.annotate(f"{p.gsd:g} cm/px", (p.time_s, p.score), textcoords="offset points", xytext=(4, -10), fontsize=7,
                        color="0.3")
    others = [p for p in pts if not p.is_lawnmower]
    for i, p in enumerate(others):
        ax.errorbar([p.time_s], [p.score], xerr=[p.time_std], yerr=[p.score_std], marker=MARKERS[i % len(MARKERS)],
                    ms=7, ls="none", capsize=3, label=p.run)
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("mission time (s)")
    ax.set_ylabel(OBJECTIVE_NAMES[objective])
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")


def fig_miou_time(rows: list[RunRow], path: Path) -> None:
    """The objective against mission time: one row per vehicle and grid point, one column per field."""
    per_field = points_by_field(rows)
    averaged = average_over_fields(per_field)
    groups = sorted({(v, g) for v, g, _ in per_field})
    fields = sorted({f for _, _, f in per_field})
    ncols = len(fields) + (len(fields) > 1)
    fig, axes = plt.subplots(len(groups), ncols, figsize=(5.2 * ncols, 4.3 * len(groups)), dpi=110, squeeze=False)
    for i, (vehicle, point) in enumerate(groups):
        objective = objective_of([r for r in rows if r.vehicle == vehicle and grid_label(r) == point])
        where = vehicle + (f", {point}" if point else "")
        for j, fld in enumerate(fields):
            _plot_curve(axes[i][j], per_field.get((vehicle, point, fld), []), f"{fld} ({where})", objective)
        if len(fields) > 1:
            _plot_curve(axes[i][-1], averaged.get((vehicle, point), []), f"averaged over {len(fields)} fields ({where})",
                        objective)
    names = sorted({OBJECTIVE_NAMES[r.objective] for r in rows if r.completed}) or [OBJECTIVE_NAMES["miou"]]
    title = " / ".join(names)
    fig.suptitle(f"{title[:1].upper() + title[1:]} against mission time\n(means over seeds, error bars: standard "
                 "deviation)", fontsize=10)
    save_figure(fig, path)


def _seed0_dirs(rows: list[RunRow], vehicle: str, fld: str) -> dict[str, Path]:
    """Run folders of seed 0 (or the lowest seed) per run name on one field."""
    out: dict[str, tuple[int, Path]] = {}
    for r in rows:
        if r.completed and r.vehicle == vehicle and r.test_field == fld:
            if r.run not in out or r.seed < out[r.run][0]:
                out[r.run] = (r.seed, Path(r.run_dir))
    return {k: v for k, (_, v) in out.items()}


def _first_field(rows: list[RunRow]) -> tuple[str, str] | None:
    done = [r for r in rows if r.completed]
    return (done[0].vehicle, done[0].test_field) if done else None


def fig_paths(rows: list[RunRow], path: Path) -> None:
    first = _first_field(rows)
    if first is None:
        return
    dirs = _seed0_dirs(rows, *first)
    shown = [name for name in PATH_RUNS if name in dirs]
    fig = plt.figure(figsize=(6.0 * max(1, len(shown)) / 1.6, 5.0), dpi=110)
    for k, name in enumerate(shown):
        ax = fig.add_subplot(1, len(shown), k + 1, projection="3d")
        with np.load(dirs[name] / TelemetryFiles.ARRAYS) as tel:
            pos = tel["position"].reshape(-1, 3)
        res = OutputSet(dirs[name]).read()
        w, h = res.field_size_m
        ax.plot(pos[:, 0], pos[:, 1], pos[:, 2], lw=0.8, color="tab:blue")
        ax.plot([0, w, w, 0, 0], [0, 0, h, h, 0], [0, 0, 0, 0, 0], color="tab:brown", lw=1.0)
        ax.set_title(f"{name}: {res.time_s.total:.0f} s, mIoU {res.miou:.3f}", fontsize=9)
        ax.set_xlabel("x east (m)", fontsize=8)
        ax.set_ylabel("y north (m)", fontsize=8)
        ax.set_zlabel("altitude (m)", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.suptitle(f"Flown paths on {first[1]} ({first[0]}), seed 0; brown: the field's extent")
    save_figure(fig, path)


def fig_gsd(rows: list[RunRow], path: Path, strategies: tuple[str, ...] = ("adaptive", "non-adaptive")) -> None:
    per: dict[str, dict[float, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        if not r.completed or r.run not in strategies:
            continue
        for img in OutputSet(r.run_dir).read().per_image:
            if img["miou"] is not None:
                per[r.run][round(img["gsd_cm"] * 4) / 4].append(img["miou"])
    fig, ax = plt.subplots(figsize=(6.5, 4.2), dpi=110)
    width = 0.08
    for k, name in enumerate(s for s in strategies if s in per):
        gs = sorted(per[name])
        means = [np.mean(per[name][g]) for g in gs]
        stds = [np.std(per[name][g]) for g in gs]
        ax.errorbar(np.array(gs) + (k - 0.5) * width, means, yerr=stds, marker="o", capsize=3, label=name)
    ax.set_xlabel("GSD (cm/px)")
    ax.set_ylabel("per-image mIoU")
    ax.set_title("Per-image mIoU against GSD (mean ± std over all images, fields and seeds)", fontsize=10)
    ax.grid(alpha=0.3)
    if per:
        ax.legend()
    else:
        ax.text(0.5, 0.5, "no completed runs of " + ", ".join(strategies), ha="center", va="center", transform=ax.transAxes)
    save_figure(fig, path)


def fig_masks(rows: list[RunRow], path: Path) -> None:
    first = _first_field(rows)
    if first is None:
        return
    dirs = _seed0_dirs(rows, *first)
    map_npz = MissionFigures.MAP_THUMBNAILS
    shown = [name for name in PATH_RUNS if name in dirs and (dirs[name] / map_npz).is_file()]
    if not shown:
        return
    with np.load(dirs[shown[0]] / map_npz) as m:
        panels = [("ground truth", m["truth"])]
    for name in shown:
        with np.load(dirs[name] / map_npz) as m:
            panels.append((name, m["fused"]))
    w, h = OutputSet(dirs[shown[0]]).read().field_size_m
    fig, axes = plt.subplots(1, len(panels), figsize=(3.4 * len(panels), 3.4 * h / max(w, 1e-9) + 1.2), dpi=110,
                             squeeze=False)
    for ax, (name, labels) in zip(axes[0], panels):
        ax.imshow(colourise(labels), interpolation="nearest", extent=(0, w, 0, h))
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("x east (m)", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0][0].set_ylabel("y north (m)", fontsize=8)
    fig.legend(handles=class_legend_handles(), loc="lower center", ncol=5, fontsize=8, frameon=False)
    fig.suptitle(f"Ground truth and fused maps on {first[1]} ({first[0]}), seed 0", fontsize=10)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    save_figure(fig, path, tight=False)


FIGURES = ("fig_miou_time.png", "fig_paths.png", "fig_gsd.png", "fig_masks.png")


def write_figures(rows: list[RunRow], out: Path) -> list[Path]:
    """All four figures into `out` (none without a completed run); returns the files written."""
    made = []
    if not any(r.completed for r in rows):
        return made
    for name, fn in zip(FIGURES, (fig_miou_time, fig_paths, fig_gsd, fig_masks)):
        fn(rows, out / name)
        if (out / name).is_file():
            made.append(out / name)
    return made
