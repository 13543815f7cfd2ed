"""What a mission says in results.json, as one typed value: MissionSummary.

MissionSummary.from_result turns a flown MissionResult into it, to_dict into the JSON payload
(accuracy, the split of mission time, the path, every image with its decision, and the whole
configuration), and from_dict reads a results.json back for the experiment runner, the figures
and the benches, so no reader looks values up by string keys. The folder it lives in is the
output set's (sim.mission.output_set).
"""
from __future__ import annotations

import dataclasses
import platform
from dataclasses import asdict, dataclass
from typing import Any

from perception.field_map import FieldMap
from perception.metrics import SegmentationScores, confusion_matrix, scores_from_confusion
from perception.regions import map_scores_in
from sim.core.classes import CLASS_NAMES
from sim.core.field import Field
from sim.core.geometry import Rect
from sim.core.objective import objective_score
from sim.mission.records import ImageRecord, MissionResult, images_per_gsd


def _scores_dict(scores: SegmentationScores) -> dict:
    return {"miou": scores.miou, "miou_interest": scores.miou_interest,
            "iou": {CLASS_NAMES[c]: scores.iou[c] for c in range(len(scores.iou))}}


def score_map(field_map: FieldMap, field: Field, eval_region_m: tuple[float, float, float, float] | None,
              objective: str = "miou") -> dict:
    """Field mIoU and the objective of the fused map (never-observed cells count as wrong), and
    the scores inside eval_region_m."""
    region = None
    if eval_region_m is not None:
        region = {"region_m": list(eval_region_m), **_scores_dict(map_scores_in(field_map, field, Rect(*eval_region_m)))}
    confusion = field_map.confusion_ if field_map.confusion_ is not None else \
        confusion_matrix(field_map.truth_of(field), field_map.labels)
    return {**_scores_dict(scores_from_confusion(confusion)), "objective": objective_score(confusion, objective),
            "observed_fraction": field_map.observed_fraction(), "region": region}


def image_row(record: ImageRecord) -> dict:
    """One per_image entry: the record with its pose flattened to x, y, z, yaw."""
    row = asdict(record)
    pose = row.pop("pose")
    return {"index": row.pop("index"), "kind": row.pop("kind"), "time_s": row.pop("time_s"), **pose, **row}


@dataclass(frozen=True)
class TimeSplit:
    """Mission time (the flown physics' clock), and its parts."""

    total: float
    flight: float
    segmentation: float
    planning: float


@dataclass(frozen=True)
class MissionSummary:
    """The contents of results.json."""

    status: str
    strategy: str
    field: str
    field_spec: str
    field_size_m: list
    init_field: dict | None
    seed: int
    gsd_levels_cm: list
    lawnmower_gsd_cm: float | None
    price_scale: float
    renderer: str
    compute_time: Any  # "measured" or seconds
    precision: str
    objective: str  # what the mission maximised (sim.core.objective)
    score: float  # the fused map's objective
    fusion: str
    miou: float
    miou_interest: float
    iou: dict
    observed_fraction: float
    eval_region: dict | None
    map_cell_m: float
    time_s: TimeSplit
    analytic_flight_time_s: float
    ruckig_flight_time_s: float
    waypoints: int
    images: int
    images_per_gsd: dict
    descents: list
    distance_m: float
    physics_steps: int
    tracking_error_m: dict
    max_capture_speed_mps: float
    wall_s: float
    wall_per_stage_s: dict
    first_waypoint_s: float | None
    machine: str
    config: dict
    per_image: list
    precision_reason: str = ""  # why `precision`: measured (with the times), cached, or forced (older results lack it)
    device: str = ""  # where the network ran: cpu or cuda (older results lack it)
    sweep_direction_deg: float = 0.0  # the coverage lanes' direction flown (degrees from east; 'auto' resolved)
    context_pass: str = "off"  # the network's context pass as run (older results lack it)

    @property
    def completed(self) -> bool:
        return self.status == "completed"

    @classmethod
    def from_result(cls, result: MissionResult) -> "MissionSummary":
        cfg, flight, legs = result.config, result.flight, result.legs
        return cls(
            status=result.status, strategy=cfg.strategy, field=result.field.name, field_spec=cfg.field_spec,
            field_size_m=[result.field.width_m, result.field.height_m], init_field=result.init or None,
            seed=cfg.seed, gsd_levels_cm=list(cfg.gsd_levels_cm), lawnmower_gsd_cm=cfg.lawnmower_gsd_cm,
            price_scale=cfg.price_scale, renderer=result.renderer,
            compute_time="measured" if cfg.compute_time_s is None else cfg.compute_time_s,
            precision=result.precision, objective=cfg.objective, score=result.scores["objective"], fusion=cfg.fusion,
            miou=result.scores["miou"], miou_interest=result.scores["miou_interest"], iou=result.scores["iou"],
            observed_fraction=result.scores["observed_fraction"], eval_region=result.scores["region"],
            map_cell_m=result.field_map.cell_px * result.field.gsd_m,
            time_s=TimeSplit(flight.time_s, flight.flight_s, flight.hover_s.get("segmentation", 0.0),
                             flight.hover_s.get("planning", 0.0)),
            analytic_flight_time_s=sum(leg.analytic_s for leg in legs),
            ruckig_flight_time_s=sum(leg.ruckig_duration_s for leg in legs),
            waypoints=len(legs), images=len(result.images), images_per_gsd=images_per_gsd(result.images),
            descents=[asdict(d) for d in result.descents], distance_m=sum(leg.distance_m for leg in legs),
            physics_steps=flight.physics_steps, tracking_error_m=flight.telemetry.tracking_stats("flight"),
            max_capture_speed_mps=max((leg.capture_speed_mps for leg in legs), default=0.0),
            wall_s=result.wall_s, wall_per_stage_s=result.stage_wall_s, first_waypoint_s=result.first_waypoint_s,
            machine=f"{platform.machine()}, {platform.python_implementation()} {platform.python_version()}",
            config=cfg.to_dict(), precision_reason=result.precision_reason, device=result.device,
            sweep_direction_deg=cfg.sweep_direction_deg(result.field), context_pass=result.context_pass,
            per_image=[{**image_row(r), **({"decision": result.decisions[r.index]} if r.index in result.decisions else {})}
                       for r in result.images],
        )

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict, source: str = "results") -> "MissionSummary":
        """A results.json payload read back; ValueError naming `source` when a key is missing or wrong."""
        if not isinstance(data, dict):
            raise ValueError(f"{source}: expected a JSON object, got {type(data).__name__}")
        fields = dataclasses.fields(cls)
        names = [f.name for f in fields if f.name in data or f.default is dataclasses.MISSING]
        missing = [n for n in names if n not in data]
        if missing:
            raise ValueError(f"{source}: not a complete mission summary (missing {', '.join(missing[:4])})")
        values = {n: data[n] for n in names}
        try:
            values["time_s"] = TimeSplit(**values["time_s"])
        except TypeError as exc:
            raise ValueError(f"{source}: time_s must hold total, flight, segmentation and planning ({exc})") from None
        return cls(**values)
