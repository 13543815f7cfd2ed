"""The mission: fly the plan, capture and segment at every stop, fuse the map, decide, insert descents.

Data path, one stage per module:
field (sim.world.field_io) -> world (sim.world.world) -> capture -> segmentation (perception.inference)
-> field map (perception.field_map) -> decision (planner.strategies) -> plan (planner.coverage)
-> trajectory + flight (sim.flight.simulator) -> next capture.

Mission time is the simulation clock of the flown physics: flight, plus hover while each image
is segmented and while each decision is made (measured wall time of that compute, or a fixed
latency for reproducible runs).
"""
from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field as dataclass_field
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from perception.field_map import FieldMap
from perception.inference import Segmenter
from perception.metrics import evaluate
from planner.altitudes import DEFAULT_GSD_LEVELS_CM, AltitudeLevels, altitude_levels
from sim.core.pose import Pose
from planner.coverage import descent_plan, field_lawnmower, footprint_rect
from sim.core.geometry import Rect
from planner.strategies import STRATEGY_NAMES, Strategy, make_strategy
from sim.core.camera import CameraModel
from sim.core.capture import Capture
from sim.core.field import Field
from sim.core.classes import CLASS_NAMES
from sim.world.field_io import resolve_field
from sim.flight.simulator import FlightDiverged, FlightSim, LegResult
from sim.offline_init import check_has_ground_truth, initialisation_data
from perception.regions import map_scores_in, observe_region
from sim.flight.trajectory import Leg, TrajectoryLimits
from sim.world.world import World

DEFAULT_INIT_FIELD_SPEC = "synthetic:1:30x20"
NOMINAL_COMPUTE_S = 0.1
"""Per-image compute time assumed when pricing a descent under --compute-time measured."""


@dataclass(frozen=True)
class MissionConfig:
    """Everything that defines a mission; validated before anything is flown or written."""

    strategy: str = "adaptive"
    field: str | None = None  # None: synthetic:SEED, the embedded default
    init_field: str = DEFAULT_INIT_FIELD_SPEC
    gsd_levels_cm: tuple[float, ...] = DEFAULT_GSD_LEVELS_CM
    lawnmower_gsd_cm: float | None = None  # lawnmower only; None: the highest level
    renderer: str = "auto"
    seed: int = 0
    compute_time_s: float | None = None  # None: measured
    weights: Path | None = None
    camera: CameraModel = CameraModel()
    limits: TrajectoryLimits = TrajectoryLimits()
    map_cell_m: float | None = 0.01
    telemetry_rate_hz: float = 20.0
    cache_dir: Path | None = None
    eval_region_m: tuple[float, float, float, float] | None = None  # x0, y0, x1, y1: also score this part
    price_scale: float = 1.0  # multiplies the price of time derived from the init field

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGY_NAMES:
            raise ValueError(f"--strategy: unknown strategy {self.strategy!r}; expected one of {', '.join(STRATEGY_NAMES)}")
        if self.lawnmower_gsd_cm is not None and self.strategy != "lawnmower":
            raise ValueError("--gsd applies to --strategy lawnmower only (adaptive strategies start at the highest level)")
        if not (math.isfinite(self.price_scale) and self.price_scale >= 0):
            raise ValueError(f"--price-scale: expected a number >= 0, got {self.price_scale!r}")
        if self.eval_region_m is not None:
            x0, y0, x1, y1 = self.eval_region_m
            if not (x1 > x0 and y1 > y0):
                raise ValueError(f"--eval-region: expected X0,Y0,X1,Y1 with X1 > X0 and Y1 > Y0 (metres), got {self.eval_region_m}")
        if self.compute_time_s is not None and not (math.isfinite(self.compute_time_s) and self.compute_time_s >= 0):
            raise ValueError(f"--compute-time: expected 'measured' or seconds >= 0, got {self.compute_time_s!r}")

    @property
    def field_spec(self) -> str:
        return self.field if self.field is not None else f"synthetic:{self.seed}"


@dataclass(frozen=True)
class ImageRecord:
    """One capture of the mission and what was made of it."""

    index: int
    kind: str  # "coverage" or "descent"
    time_s: float
    pose: Pose
    gsd_cm: float
    sigma: float
    miou: float
    segment_s: float
    leg_flown_s: float
    leg_ruckig_s: float
    capture_speed_mps: float


@dataclass(frozen=True)
class DescentRecord:
    parent_image: int
    altitude_m: float
    gsd_cm: float
    images: int
    sigma_hmax: float
    sigma_hprime: float
    learned: bool


@dataclass
class MissionResult:
    """What a mission produced; sim.results turns it into files."""

    config: MissionConfig
    field: Field
    status: str
    images: list[ImageRecord]
    descents: list[DescentRecord]
    legs: list[LegResult]
    field_map: FieldMap
    flight: FlightSim
    renderer: str
    init: dict
    wall_s: float
    scores: dict = dataclass_field(default_factory=dict)


class MissionObserver(Protocol):
    """Receives the mission as it happens (the video recorder is one)."""

    def on_start(self, client: int, field: Field, field_map: FieldMap, caption: str) -> None: ...

    def on_flight_sample(self, t: float, position: tuple[float, float, float], quaternion: tuple) -> None: ...

    def on_capture(self, capture: Capture, prediction: np.ndarray, field_map: FieldMap, record: ImageRecord) -> None: ...


def descent_time_s(camera: CameraModel, limits: TrajectoryLimits, h_max: float, h_prime: float,
                   per_image_compute_s: float) -> float:
    """Extra mission time of one descent at h_prime over an interior h_max region.

    Ruckig durations (the same limits the flight uses) of w_i -> sub-plan -> w_{i+1} minus the
    direct leg w_i -> w_{i+1}, plus the compute hover at each extra image.
    """
    fw, _ = camera.footprint(h_max)
    parent = Pose(0.0, 0.0, h_max)
    nxt = Pose(fw, 0.0, h_max)
    sub = descent_plan(camera, parent, h_prime, nxt)
    points = [(parent.x, parent.y, parent.z)] + [(w.x, w.y, w.z) for w in sub] + [(nxt.x, nxt.y, nxt.z)]
    via = sum(Leg(a, b, 0.0, 0.0, limits).duration_s for a, b in zip(points, points[1:]))
    direct = Leg(points[0], points[-1], 0.0, 0.0, limits).duration_s
    return via - direct + len(sub) * per_image_compute_s


def lawnmower_time_s(camera: CameraModel, limits: TrajectoryLimits, width_m: float, height_m: float,
                     altitude_m: float, per_image_compute_s: float) -> float:
    """Mission time of a whole-field lawnmower at altitude_m from its first waypoint: Ruckig legs + compute."""
    plan = field_lawnmower(camera, width_m, height_m, altitude_m)
    points = [(w.x, w.y, w.z) for w in plan]
    legs = sum(Leg(a, b, 0.0, 0.0, limits).duration_s for a, b in zip(points, points[1:]))
    return legs + len(plan) * per_image_compute_s


@dataclass
class _PendingDescent:
    parent_image: int
    rect: Rect
    sigma_hmax: float
    altitude_m: float
    remaining: int
    captures: list = dataclass_field(default_factory=list)
    predictions: list = dataclass_field(default_factory=list)


@dataclass(frozen=True)
class _Stop:
    waypoint: Pose
    kind: str  # "coverage" | "descent"


class Mission:
    """Conductor of one mission; build with a config, then run()."""

    def __init__(self, config: MissionConfig, progress: Callable[[int, int], None] | None = None,
                 log: Callable[[str], None] | None = None) -> None:
        self.config = config
        self.progress = progress
        self.log = log or (lambda msg: None)
        # validate cheap inputs first: nothing is loaded or written for a bad level or strategy
        self.levels: AltitudeLevels = altitude_levels(config.camera, config.gsd_levels_cm)
        if config.strategy == "lawnmower":
            gsd = config.lawnmower_gsd_cm if config.lawnmower_gsd_cm is not None else max(self.levels.gsd_cm)
            self.plan_altitude = altitude_levels(config.camera, [gsd]).h_max
        else:
            if len(self.levels) < 2:
                raise ValueError(f"--gsd-levels: strategy {config.strategy!r} needs at least two levels, got {self.levels.gsd_cm}")
            self.plan_altitude = self.levels.h_max

    # ------------------------------------------------------------------ set-up
    def _init_field(self) -> Field | None:
        """The labelled init field (checked before anything expensive is loaded); None for lawnmower."""
        if self.config.strategy == "lawnmower":
            return None
        init_field = resolve_field(self.config.init_field, cache_dir=self.config.cache_dir)
        check_has_ground_truth(init_field, f"--init-field {self.config.init_field}")
        return init_field

    def _strategy(self, init_field: Field | None, segmenter: Segmenter) -> tuple[Strategy, dict]:
        cfg = self.config
        if init_field is None:
            return make_strategy("lawnmower"), {}
        self.log(f"initialising the decision function on {init_field.name}")
        t0 = time.perf_counter()
        data, cached = initialisation_data(init_field, self.levels, segmenter, cfg.renderer, cfg.cache_dir)
        per_image = cfg.compute_time_s if cfg.compute_time_s is not None else NOMINAL_COMPUTE_S
        h_max = self.levels.h_max
        n_regions = len(data.regions)

        def lawnmower_extra_time_s(h: float) -> float:
            """Extra time per h_max region of covering the init field at h instead of h_max."""
            lm = [lawnmower_time_s(cfg.camera, cfg.limits, init_field.width_m, init_field.height_m, a, per_image)
                  for a in (h, h_max)]
            return (lm[0] - lm[1]) / n_regions

        strategy = make_strategy(
            cfg.strategy, levels=self.levels, init_data=data,
            descent_time_s=lambda h: descent_time_s(cfg.camera, cfg.limits, h_max, h, per_image),
            lawnmower_extra_time_s=lawnmower_extra_time_s, price_scale=cfg.price_scale,
            random_state=cfg.seed,
        )
        info = {"field": init_field.name, "spec": cfg.init_field, "from_cache": cached,
                "regions": len(data.regions), "images": data.meta.get("images"),
                "o_rows": int(len(data.o_rows())), "i_rows": int(len(data.i_rows())),
                "time_price_per_s": getattr(getattr(strategy, "rule", None), "time_price_per_s", None),
                "mean_miou_per_level": {f"{g:g}": float(np.nanmean(data.miou_at(k)))
                                        for k, g in enumerate(self.levels.gsd_cm)},
                "wall_s": round(time.perf_counter() - t0, 3)}
        return strategy, info

    # ------------------------------------------------------------------ the mission
    def run(self, observer: MissionObserver | None = None) -> MissionResult:
        cfg = self.config
        wall0 = time.perf_counter()
        field = resolve_field(cfg.field_spec, cache_dir=cfg.cache_dir)
        init_field = self._init_field()
        segmenter = Segmenter(cfg.weights)
        strategy, init_info = self._strategy(init_field, segmenter)
        camera, h_max = cfg.camera, self.plan_altitude
        coverage = field_lawnmower(camera, field.width_m, field.height_m, h_max)
        route = [_Stop(w, "coverage") for w in coverage]
        field_rect = field.rect
        images: list[ImageRecord] = []
        descents: list[DescentRecord] = []
        fmap = FieldMap.for_field(field, cfg.map_cell_m)
        world = World(field, renderer=cfg.renderer, cache_dir=cfg.cache_dir)
        home = (min(max(coverage[0].x, 0.0), field.width_m), min(max(coverage[0].y, 0.0), field.height_m))
        flight = FlightSim(client=world.client, limits=cfg.limits, home=home, telemetry_rate_hz=cfg.telemetry_rate_hz)
        segmenter.warmup(camera.image_height_px, camera.image_width_px)  # tracing is not charged to the mission
        if observer is not None:
            flight.sample_hook = observer.on_flight_sample
            observer.on_start(world.client, field, fmap, f"{cfg.strategy} on {field.name}")
        status = "completed"
        pending: _PendingDescent | None = None
        self.log(f"flying {len(coverage)} waypoints at {h_max:.2f} m over {field.name} ({cfg.strategy})")
        try:
            index = 0
            while index < len(route):
                stop = route[index]
                wp = stop.waypoint
                leg = flight.fly_to(wp)
                capture = world.capture(camera, flight.pose(), time_s=flight.time_s)
                t0 = time.perf_counter()
                prediction = segmenter.segment(capture.rgb)
                segment_s = time.perf_counter() - t0
                flight.hover(self._latency(segment_s), "segmentation")
                fmap.add_capture(capture, prediction)
                region = footprint_rect(camera, wp)
                sigma = observe_region([capture], [prediction], field, region).sigma
                record = ImageRecord(
                    index=len(images), kind=stop.kind, time_s=capture.time_s, pose=capture.pose,
                    gsd_cm=100.0 * capture.gsd_m, sigma=sigma, miou=evaluate(capture.labels, prediction).miou,
                    segment_s=segment_s, leg_flown_s=leg.flown_s, leg_ruckig_s=leg.ruckig_duration_s,
                    capture_speed_mps=leg.capture_speed_mps,
                )
                images.append(record)
                if observer is not None:
                    observer.on_capture(capture, prediction, fmap, record)
                t0 = time.perf_counter()
                if stop.kind == "coverage" and cfg.strategy != "lawnmower":
                    decision = strategy.decide(sigma, h_max)
                    if decision.descend:
                        nxt = route[index + 1].waypoint if index + 1 < len(route) else None
                        sub = descent_plan(camera, wp, decision.altitude_m, nxt, within=field_rect)
                        route[index + 1:index + 1] = [_Stop(w, "descent") for w in sub]
                        pending = _PendingDescent(record.index, region, sigma, decision.altitude_m, len(sub))
                    flight.hover(self._latency(time.perf_counter() - t0), "planning")
                elif stop.kind == "descent" and pending is not None:
                    pending.captures.append(capture)
                    pending.predictions.append(prediction)
                    pending.remaining -= 1
                    if pending.remaining == 0:
                        seen = observe_region(pending.captures, pending.predictions, field, pending.rect)
                        learned = strategy.observe_descent(pending.sigma_hmax, seen.sigma, h_max, pending.altitude_m)
                        descents.append(DescentRecord(
                            pending.parent_image, pending.altitude_m, 100.0 * camera.gsd(pending.altitude_m),
                            len(pending.captures), pending.sigma_hmax, seen.sigma, learned))
                        pending = None
                        flight.hover(self._latency(time.perf_counter() - t0), "planning")
                index += 1
                if self.progress is not None:
                    self.progress(index, len(route))
        except FlightDiverged as exc:
            status = f"diverged: {exc.reason}"
            self.log(f"mission stopped: {status}")
        finally:
            renderer = world.renderer
            world.close()
        scores = fmap.evaluate(field.labels)
        region_scores = None
        if cfg.eval_region_m is not None:
            rs = map_scores_in(fmap, field, Rect(*cfg.eval_region_m))
            region_scores = {"region_m": list(cfg.eval_region_m), "miou": rs.miou, "miou_interest": rs.miou_interest,
                             "iou": {CLASS_NAMES[c]: rs.iou[c] for c in range(len(rs.iou))}}
        return MissionResult(
            config=cfg, field=field, status=status, images=images, descents=descents, legs=list(flight.legs),
            field_map=fmap, flight=flight, renderer=renderer, init=init_info,
            wall_s=time.perf_counter() - wall0,
            scores={"miou": scores.miou, "miou_interest": scores.miou_interest,
                    "iou": {CLASS_NAMES[c]: scores.iou[c] for c in range(len(scores.iou))},
                    "observed_fraction": fmap.observed_fraction(), "region": region_scores},
        )

    def _latency(self, measured_s: float) -> float:
        return measured_s if self.config.compute_time_s is None else self.config.compute_time_s


def images_per_gsd(images: list[ImageRecord]) -> dict[str, int]:
    counts = Counter(f"{r.gsd_cm:.2f}" for r in images)
    return dict(sorted(counts.items(), key=lambda kv: float(kv[0])))
