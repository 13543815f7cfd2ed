"""Mission scores and outputs: the fused map scored against the truth, results.json, figures and
telemetry.

The output folder (--out) is written as a whole: every output (results.json, trajectory.png,
map.png, map.npz, telemetry.npz, telemetry.csv, and a video whose path lies inside the folder) goes into a
temporary sibling folder, which is renamed into place only when it is complete, replacing the
previous run's folder then (sim.core.io.atomic_dir). An error or an interrupt (Ctrl-C, SIGTERM)
before that removes the temporary folder and leaves the old one as it was. So a folder named by
--out holds one complete run, or nothing; results.json is written last and its presence still
means the set is complete. Because the folder is replaced, it may hold only a previous run's
outputs (check_output_folder refuses anything else before the mission starts), and its parent
must be writable.
"""
from __future__ import annotations

import os
import platform
import tempfile
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path
from typing import Iterator

import numpy as np

from perception.field_map import FieldMap
from perception.metrics import SegmentationScores
from perception.regions import map_scores_in
from sim.core.classes import CLASS_NAMES, label_thumbnail
from sim.core.field import Field
from sim.core.geometry import Rect
from sim.core.io import atomic_dir, write_json_atomic
from sim.mission.records import ImageRecord, MissionResult, images_per_gsd

RESULTS_FILE = "results.json"
OUTPUT_FILES = (RESULTS_FILE, "trajectory.png", "map.png", "map.npz", "telemetry.npz", "telemetry.csv")
"""What write_outputs puts in the output folder (a video inside it comes on top)."""


def _scores_dict(scores: SegmentationScores) -> dict:
    return {"miou": scores.miou, "miou_interest": scores.miou_interest,
            "iou": {CLASS_NAMES[c]: scores.iou[c] for c in range(len(scores.iou))}}


def score_map(field_map: FieldMap, field: Field, eval_region_m: tuple[float, float, float, float] | None) -> dict:
    """Field mIoU of the fused map (never-observed cells count as wrong), and inside eval_region_m."""
    region = None
    if eval_region_m is not None:
        region = {"region_m": list(eval_region_m), **_scores_dict(map_scores_in(field_map, field, Rect(*eval_region_m)))}
    return {**_scores_dict(field_map.evaluate(field.labels)), "observed_fraction": field_map.observed_fraction(),
            "region": region}


def image_row(record: ImageRecord) -> dict:
    """One per_image entry: the record with its pose flattened to x, y, z, yaw."""
    row = asdict(record)
    pose = row.pop("pose")
    return {"index": row.pop("index"), "kind": row.pop("kind"), "time_s": row.pop("time_s"), **pose, **row}


def results_dict(result: MissionResult) -> dict:
    """The results.json payload: accuracy, the split of mission time, the path and every image."""
    cfg = result.config
    flight = result.flight
    legs = result.legs
    seg = flight.hover_s.get("segmentation", 0.0)
    plan = flight.hover_s.get("planning", 0.0)
    stats = flight.telemetry.tracking_stats("flight")
    return {
        "status": result.status,
        "strategy": cfg.strategy,
        "field": result.field.name,
        "field_spec": cfg.field_spec,
        "field_size_m": [result.field.width_m, result.field.height_m],
        "init_field": result.init or None,
        "seed": cfg.seed,
        "gsd_levels_cm": list(cfg.gsd_levels_cm),
        "lawnmower_gsd_cm": cfg.lawnmower_gsd_cm,
        "price_scale": cfg.price_scale,
        "renderer": result.renderer,
        "compute_time": "measured" if cfg.compute_time_s is None else cfg.compute_time_s,
        "miou": result.scores["miou"],
        "miou_interest": result.scores["miou_interest"],
        "iou": result.scores["iou"],
        "observed_fraction": result.scores["observed_fraction"],
        "eval_region": result.scores["region"],
        "map_cell_m": result.field_map.cell_px * result.field.gsd_m,
        "time_s": {"total": flight.time_s, "flight": flight.flight_s, "segmentation": seg, "planning": plan},
        "analytic_flight_time_s": sum(leg.analytic_s for leg in legs),
        "ruckig_flight_time_s": sum(leg.ruckig_duration_s for leg in legs),
        "waypoints": len(legs),
        "images": len(result.images),
        "images_per_gsd": images_per_gsd(result.images),
        "descents": [asdict(d) for d in result.descents],
        "distance_m": sum(leg.distance_m for leg in legs),
        "physics_steps": flight.physics_steps,
        "tracking_error_m": stats,
        "max_capture_speed_mps": max((leg.capture_speed_mps for leg in legs), default=0.0),
        "wall_s": result.wall_s,
        "wall_per_stage_s": result.stage_wall_s,
        "first_waypoint_s": result.first_waypoint_s,
        "machine": f"{platform.machine()}, {platform.python_implementation()} {platform.python_version()}",
        "per_image": [{**image_row(r), **({"decision": result.decisions[r.index]} if r.index in result.decisions else {})}
                      for r in result.images],
    }


def _is_output_name(path: Path) -> bool:
    """What a run writes into its folder: an output, a video (also in a subfolder), a temporary."""
    if path.is_dir() and not path.is_symlink():
        return all(p.is_dir() or p.suffix.lower() == ".mp4" for p in path.rglob("*"))
    return path.is_file() and (path.name in OUTPUT_FILES or path.suffix.lower() == ".mp4"
                               or (path.name.startswith(".") and ".tmp" in path.name))


def check_output_folder(out: str | Path, option: str = "--out") -> None:
    """Before anything loads: `out` can become a complete output set. It must be a folder or not
    exist yet, hold nothing but a previous run's outputs (it is replaced as a whole), and its
    parent must let a temporary folder be made (the new set is built there)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{option} {out}: exists and is not a folder (expected a folder for {RESULTS_FILE}, "
                         "figures and telemetry)")
    if out.is_dir():
        foreign = sorted(p.name + ("/" if p.is_dir() else "") for p in out.iterdir() if not _is_output_name(p))
        if foreign:
            raise ValueError(f"{option} {out}: the folder holds files that are not a run's outputs "
                             f"({', '.join(foreign[:3])}{', ...' if len(foreign) > 3 else ''}); a run replaces its "
                             "output folder as a whole, so choose a new folder, an empty one or a previous run's")
    resolved = out.resolve()
    if resolved.parent == resolved:
        raise ValueError(f"{option} {out}: the root folder cannot be an output folder")
    check_creatable(resolved.parent, f"{option} {out}")


def check_creatable(folder: Path, what: str) -> None:
    """Make and remove a temporary folder in `folder` or its nearest existing ancestor: the only
    reliable test that files can be created there (permissions, read-only mounts, /proc)."""
    base = folder
    while not base.exists():
        base = base.parent
    if not base.is_dir():
        raise ValueError(f"{what}: cannot create a folder under {base}, which is a file")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".uavsim-probe-", dir=base))
    except OSError as exc:
        raise ValueError(f"{what}: cannot create files under {base} ({exc.strerror or exc})") from None


@contextmanager
def output_set(out_dir: str | Path) -> Iterator[Path]:
    """Yield an empty staging folder beside out_dir; when the block completes it becomes out_dir
    as a whole (the previous set replaced only then). On an exception or interrupt the staging
    folder is removed and out_dir is left as it was. A symbolic link is followed (its target is
    replaced, the link kept). A folder holding anything but a run's outputs is refused, never
    replaced (check_output_folder)."""
    check_output_folder(out_dir, "output folder")
    with atomic_dir(Path(out_dir).resolve(), replace=True) as staging:
        yield staging


def write_outputs(result: MissionResult, out_dir: str | Path) -> Path:
    """Write the complete output set to out_dir (atomically, see the module docstring)."""
    with output_set(out_dir) as staging:
        write_output_files(result, staging)
    return Path(out_dir) / RESULTS_FILE


def write_output_files(result: MissionResult, out: Path) -> Path:
    """Figures and telemetry first, results.json last, into `out` (a staging folder of output_set)."""
    from sim.mission.plots import plot_map, plot_trajectory  # matplotlib: 0.35 s of import, not before take-off

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    flight = result.flight
    title = f"{result.config.strategy} on {result.field.name}: mIoU {result.scores['miou']:.3f}, {flight.time_s:.0f} s"
    arrays = flight.telemetry.arrays()
    positions = arrays["position"].reshape(-1, 3)
    caps = np.array([r.pose.position for r in result.images]).reshape(-1, 3)
    gsd = np.array([r.gsd_cm for r in result.images])
    plot_trajectory(out / "trajectory.png", positions, caps, gsd, (result.field.width_m, result.field.height_m), title)
    fmap = result.field_map
    truth = fmap.ground_truth(result.field.labels)

    def thumbnails(size: int) -> tuple[np.ndarray, np.ndarray]:
        return fmap.display_thumbnail(size, size)[0], label_thumbnail(truth, size, size)[0]

    # map.png's panels are ~650 px wide: an 800 px thumbnail keeps every shown pixel and halves
    # matplotlib's resampling; map.npz keeps 1600 px for the sweeps' mask figures
    plot_map(out / "map.png", *thumbnails(800), title, (result.field.width_m, result.field.height_m))
    fused, truth_shown = thumbnails(1600)
    np.savez_compressed(out / "map.npz", fused=fused, truth=truth_shown)
    flight.telemetry.save_npz(out / "telemetry.npz")
    flight.telemetry.save_csv(out / "telemetry.csv")
    path = out / RESULTS_FILE
    write_json_atomic(path, results_dict(result))
    return path

