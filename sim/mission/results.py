"""Mission scores and outputs: the fused map scored against the truth, results.json (written
last, atomically), figures and telemetry."""
from __future__ import annotations

import platform
from dataclasses import asdict
from pathlib import Path

import numpy as np

from perception.field_map import FieldMap
from perception.metrics import SegmentationScores
from perception.regions import map_scores_in
from sim.core.classes import CLASS_NAMES, label_thumbnail
from sim.core.field import Field
from sim.core.geometry import Rect
from sim.core.io import write_json_atomic
from sim.mission.plots import plot_map, plot_trajectory
from sim.mission.records import ImageRecord, MissionResult, images_per_gsd

RESULTS_FILE = "results.json"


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
        "machine": f"{platform.machine()}, {platform.python_implementation()} {platform.python_version()}",
        "per_image": [image_row(r) for r in result.images],
    }


def write_outputs(result: MissionResult, out_dir: str | Path) -> Path:
    """Figures and telemetry first, results.json last: its presence means the set is complete."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    flight = result.flight
    title = f"{result.config.strategy} on {result.field.name}: mIoU {result.scores['miou']:.3f}, {flight.time_s:.0f} s"
    arrays = flight.telemetry.arrays()
    positions = arrays["position"].reshape(-1, 3)
    caps = np.array([r.pose.position for r in result.images]).reshape(-1, 3)
    gsd = np.array([r.gsd_cm for r in result.images])
    plot_trajectory(out / "trajectory.png", positions, caps, gsd, (result.field.width_m, result.field.height_m), title)
    fmap = result.field_map
    shown = [label_thumbnail(labels, 1600, 1600)[0] for labels in (fmap.display_labels(), fmap.ground_truth(result.field.labels))]
    plot_map(out / "map.png", *shown, title, (result.field.width_m, result.field.height_m))
    flight.telemetry.save_npz(out / "telemetry.npz")
    flight.telemetry.save_csv(out / "telemetry.csv")
    path = out / RESULTS_FILE
    write_json_atomic(path, results_dict(result))
    return path

