"""The conductor: one mission along the data path.

field (sim.world.field_io) -> world (sim.world.world) -> capture -> segmentation
(perception.inference) -> field map (perception.field_map) -> decision (planner.strategies)
-> route (planner.route) -> trajectory + flight (sim.flight.simulator) -> next capture.

Mission time is the simulation clock of the flown physics: flight, plus hover while each image
is segmented and while each decision is made (measured wall time of that compute, or a fixed
latency for reproducible runs).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from dataclasses import field as dataclass_field
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from perception.field_map import FieldMap
from perception.inference import Segmenter
from perception.metrics import evaluate
from perception.regions import observe_region, region_summary
from perception.weights import load_metadata, weights_bands, weights_for_bands
from planner.altitudes import AltitudeLevels, altitude_levels
from planner.coverage import coverage_plan
from planner.route import COVERAGE, Descent, Route, Stop
from planner.strategies import Strategy, variant_of
from sim.core.capture import Capture
from sim.core.field import Field
from sim.core.process import process_age_s
from sim.flight.simulator import CAPTURE_TOLERANCE_M, FlightDiverged, FlightSim, LegResult
from sim.mission.config import MissionConfig
from sim.mission.offline_init import build_strategy, check_has_ground_truth
from sim.mission.records import Compute, DescentRecord, ImageRecord, MissionResult, StageClock
from sim.mission.results import score_map
from sim.world.field_io import resolve_field
from sim.world.world import World

FLIGHT_STAGE = "during the flight"


def decision_row(decision) -> dict:
    """A decision as results.json keeps it: descend, the altitude and the rule's reasons (gains,
    prices; numpy values become plain ones when written, sim.core.io.finite_or_none)."""
    return {"descend": decision.descend, "altitude_m": decision.altitude_m, **decision.details}


class MissionObserver(Protocol):
    """Receives the mission as it happens (the video recorder is one)."""

    def on_start(self, client: int, field: Field, field_map: FieldMap, caption: str) -> None: ...

    def on_flight_sample(self, t: float, position: tuple[float, float, float], quaternion: tuple) -> None: ...

    def on_capture(self, capture: Capture, prediction: np.ndarray, field_map: FieldMap, record: ImageRecord) -> None: ...


@dataclass
class _Rig:
    """Everything a running mission holds: the stages and what they have produced so far."""

    field: Field
    world: World
    flight: FlightSim
    segmenter: Segmenter
    strategy: Strategy
    init_info: dict
    route: Route
    field_map: FieldMap
    h_max: float
    images: list[ImageRecord] = dataclass_field(default_factory=list)
    decisions: dict[int, dict] = dataclass_field(default_factory=dict)  # image index -> decision and its reasons
    descents: list[DescentRecord] = dataclass_field(default_factory=list)
    clock: StageClock = dataclass_field(default_factory=StageClock)
    first_waypoint_s: float | None = None  # process age when the first waypoint was reached


class Mission:
    """Conductor of one mission; build with a config, then run()."""

    def __init__(self, config: MissionConfig, progress: Callable[[int, int], None] | None = None,
                 log: Callable[[str], None] | None = None) -> None:
        self.config = config
        self.progress = progress
        self.log = log or (lambda msg: None)
        self.stage = "while loading the fields"  # where the mission is, for a message when it is interrupted
        # validate cheap inputs first: nothing is loaded or written for a bad level or strategy
        self.levels: AltitudeLevels = altitude_levels(config.camera, config.gsd_levels_cm)
        if not config.adaptive:
            gsd = config.lawnmower_gsd_cm if config.lawnmower_gsd_cm is not None else max(self.levels.gsd_cm)
            self.plan_altitude = altitude_levels(config.camera, [gsd]).h_max
        else:
            if len(self.levels) < 2:
                raise ValueError(f"--gsd-levels: strategy {config.strategy!r} needs at least two levels, got {self.levels.gsd_cm}")
            self.plan_altitude = self.levels.h_max

    # ------------------------------------------------------------------ the mission
    def run(self, observer: MissionObserver | None = None) -> MissionResult:
        """Fly the route: at every stop capture, segment, fuse, decide; then score."""
        wall0 = time.perf_counter()
        rig = self._prepare(observer)
        status = "completed"
        try:
            for stop in rig.route:
                leg = self._fly(rig, stop)
                capture = self._capture(rig)
                prediction, confidence, compute = self._segment(rig, capture)
                self._fuse(rig, capture, prediction)
                record = self._record(rig, stop, capture, prediction, confidence, leg, compute)
                self._show(rig, observer, capture, prediction, record)
                self._decide(rig, stop, record, (capture, prediction, confidence))
                if self.progress is not None:
                    self.progress(rig.route.done, len(rig.route))
        except FlightDiverged as exc:
            status = f"diverged: {exc.reason}"
            self.log(f"mission stopped: {status}")
        finally:
            renderer = rig.world.renderer
            rig.world.close()
        return MissionResult(
            config=self.config, field=rig.field, status=status, images=rig.images, descents=rig.descents,
            legs=list(rig.flight.legs), field_map=rig.field_map, flight=rig.flight, renderer=renderer,
            init=rig.init_info, wall_s=time.perf_counter() - wall0,
            scores=score_map(rig.field_map, rig.field, self.config.eval_region_m), stage_wall_s=rig.clock.totals(),
            first_waypoint_s=rig.first_waypoint_s, decisions=rig.decisions,
        )

    # ------------------------------------------------------------------ the stages
    def _prepare(self, observer: MissionObserver | None) -> _Rig:
        """Load the fields, initialise the strategy, build the route, the map, the world and the flight."""
        cfg = self.config
        clock = StageClock()  # the start-up's parts, reported beside the loop's stages
        with clock("start-up: fields"):
            field = resolve_field(cfg.field_spec, cache_dir=cfg.cache_dir)
            self._check_resolvable(field, "--field")
            cfg.check_field(field, "--field", self.plan_altitude)
            cfg.check_eval_region(field)
            init_field = self._init_field()
        self.stage = "while loading the network"
        with clock("start-up: network"):
            segmenter = Segmenter(self._weights_for(field, init_field))
        self.stage = "during the offline initialisation"
        with clock("start-up: initialisation"):
            strategy, init_info = build_strategy(cfg, self.levels, init_field, segmenter, self.log)
        self.stage = "while building the world"
        with clock("start-up: world"):
            coverage = coverage_plan(cfg.camera, field.data_mask, self.plan_altitude, margin_m=CAPTURE_TOLERANCE_M)
            route = Route(coverage, cfg.camera, within=field.rect, data=field.data_mask,
                          chain=variant_of(cfg.strategy).chain)
            field_map = FieldMap.for_field(field, cfg.map_cell_m)
            world = World(field, renderer=cfg.renderer, cache_dir=cfg.cache_dir)
            first = coverage[0]
            home = (min(max(first.x, 0.0), field.width_m), min(max(first.y, 0.0), field.height_m))
            flight = FlightSim(client=world.client, params=cfg.profile.params, limits=cfg.limits, home=home,
                               telemetry_rate_hz=cfg.telemetry_rate_hz, wind=cfg.wind(), sensor_noise=cfg.noise())
        with clock("start-up: warm-up"):
            segmenter.warmup(cfg.camera.image_height_px, cfg.camera.image_width_px)  # tracing is not charged to the mission
        if observer is not None:
            flight.sample_hook = observer.on_flight_sample
            observer.on_start(world.client, field, field_map, f"{cfg.strategy} on {field.name}")
        if self.progress is not None:
            self.progress(0, len(route))
        self.stage = FLIGHT_STAGE
        self.log(f"flying {len(coverage)} waypoints at {self.plan_altitude:.2f} m over {field.name} ({cfg.strategy})")
        return _Rig(field, world, flight, segmenter, strategy, init_info, route, field_map, self.plan_altitude, clock=clock)

    def _init_field(self) -> Field | None:
        """The labelled init field (checked before anything expensive is loaded); None for lawnmower."""
        if not self.config.adaptive:
            return None
        init_field = resolve_field(self.config.init_field, cache_dir=self.config.cache_dir)
        check_has_ground_truth(init_field, f"--init-field {self.config.init_field}")
        self._check_resolvable(init_field, "--init-field")
        self.config.check_field(init_field, "--init-field", self.levels.h_min)  # the price of time plans it at h_min
        return init_field

    def _check_resolvable(self, field: Field, role: str) -> None:
        """Refuse a GSD finer than the field's own: its images would be upsampled texture, detail
        that is not there, scored as if it were."""
        finest = min(self.levels.gsd_cm) if self.config.adaptive else 100.0 * self.config.camera.gsd(self.plan_altitude)
        if finest < 100.0 * field.gsd_m * (1.0 - 1e-9):
            option = "--gsd" if not self.config.adaptive and self.config.lawnmower_gsd_cm is not None else "--gsd-levels"
            raise ValueError(f"{option}: {finest:g} cm/px is finer than {role} {field.name}'s own {100 * field.gsd_m:g} cm/px "
                             "(it would render upsampled texture); use levels of at least the field's GSD")

    def _weights_for(self, field: Field, init_field: Field | None) -> Path:
        """--weights, or the shipped weights for the field's bands; the network must expect the
        bands of every field it will see (no silent fallback)."""
        path = self.config.weights if self.config.weights is not None else weights_for_bands(field.bands)
        bands = weights_bands(load_metadata(path))
        for role, f in (("--field", field), ("--init-field", init_field)):
            if f is not None and tuple(f.bands) != bands:
                raise ValueError(f"{role} {f.name} has bands {'/'.join(f.bands)}, but the network {path} expects "
                                 f"{'/'.join(bands)}; choose fields and weights of the same bands")
        return path

    def _fly(self, rig: _Rig, stop: Stop) -> LegResult:
        with rig.clock("flight"):
            leg = rig.flight.fly_to(stop.pose)
        if rig.first_waypoint_s is None:
            rig.first_waypoint_s = process_age_s()
        return leg

    def _capture(self, rig: _Rig) -> Capture:
        """The image at the pose the vehicle actually holds, with its ground truth."""
        with rig.clock("capture"):
            return rig.world.capture(self.config.camera, rig.flight.pose(), time_s=rig.flight.time_s)

    def _segment(self, rig: _Rig, capture: Capture) -> tuple[np.ndarray, np.ndarray, Compute]:
        """The network's labels and confidences for the image; the vehicle hovers while it runs."""
        if capture.bands != rig.segmenter.bands:
            raise ValueError(f"capture bands {capture.bands} differ from the network's {rig.segmenter.bands}")
        with rig.clock("segmentation"), Compute(rig.segmenter.max_threads) as compute:
            prediction, confidence = rig.segmenter.segment_with_confidence(capture.rgb)
        with rig.clock("flight"):
            rig.flight.hover(self._latency(compute.network_s), "segmentation")
        return prediction, confidence, compute

    def _fuse(self, rig: _Rig, capture: Capture, prediction: np.ndarray) -> None:
        with rig.clock("map fusion"):
            rig.field_map.add_capture(capture, prediction)

    def _record(self, rig: _Rig, stop: Stop, capture: Capture, prediction: np.ndarray, confidence: np.ndarray,
                leg: LegResult, compute: Compute) -> ImageRecord:
        """The image's row: where and when, what it shows of the stop's footprint, its image mIoU."""
        with rig.clock("region statistics"):
            summary = region_summary(capture, prediction, confidence, rig.field, rig.route.region(stop))
        with rig.clock("evaluation"):
            miou = evaluate(capture.labels, prediction).miou
        record = ImageRecord(
            index=len(rig.images), kind=stop.kind, time_s=capture.time_s, pose=capture.pose,
            gsd_cm=100.0 * capture.gsd_m, sigma=summary.sigma, crop=summary.crop, weed=summary.weed,
            uncertainty=summary.uncertainty, miou=miou, segment_s=compute.wall_s,
            compute_s=self._latency(compute.network_s), leg_flown_s=leg.flown_s, leg_ruckig_s=leg.ruckig_duration_s,
            capture_speed_mps=leg.capture_speed_mps,
        )
        rig.images.append(record)
        return record

    def _show(self, rig: _Rig, observer: MissionObserver | None, capture: Capture, prediction: np.ndarray,
              record: ImageRecord) -> None:
        if observer is not None:
            with rig.clock("video"):
                observer.on_capture(capture, prediction, rig.field_map, record)

    def _decide(self, rig: _Rig, stop: Stop, record: ImageRecord, observation: tuple) -> None:
        """At a coverage stop: descend or continue. At a descent's last stop: learn from it.
        The vehicle hovers for the time the decision takes."""
        if not self.config.adaptive:
            return
        with rig.clock("decision"), Compute(threads=1) as compute:
            decided = self._plan(rig, stop, record, observation)
        if decided:
            with rig.clock("flight"):
                rig.flight.hover(self._latency(compute.network_s), "planning")

    def _plan(self, rig: _Rig, stop: Stop, record: ImageRecord, observation: tuple) -> bool:
        """Descend or continue at a coverage stop; learn at a descent's last stop. False: nothing to decide."""
        if stop.kind == COVERAGE:
            decision = rig.strategy.decide(record.summary, rig.h_max, rig.route.chain_context(stop))
            rig.decisions[record.index] = decision_row(decision)
            if decision.descend:
                rig.route.descend(stop, decision.altitude_m, record.index, record.sigma)
            return True
        finished = rig.route.observe(stop, observation)
        if finished is None:
            return False
        self._learn(rig, finished)
        return True

    def _learn(self, rig: _Rig, descent: Descent) -> None:
        """What the descent revealed (the parent region's summary at h') goes to the strategy."""
        captures, predictions, confidences = zip(*descent.observations)
        seen = observe_region(list(captures), list(predictions), rig.field, descent.region, confidences=list(confidences))
        at_hmax = rig.images[descent.parent_image].summary
        learned = rig.strategy.observe_descent(at_hmax, seen.summary, rig.h_max, descent.altitude_m)
        rig.descents.append(DescentRecord(
            descent.parent_image, descent.altitude_m, 100.0 * self.config.camera.gsd(descent.altitude_m),
            descent.stops, descent.sigma_hmax, seen.sigma, learned))

    def _latency(self, measured_s: float) -> float:
        return measured_s if self.config.compute_time_s is None else self.config.compute_time_s
