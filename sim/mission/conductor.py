"""The conductor: one mission along the data path, steppable from outside.

field (sim.world.field_io) -> world (sim.world.world) -> capture -> segmentation
(perception.inference) -> field map (perception.field_map) -> decision (a planner rule)
-> route (planner.route) -> trajectory + flight (sim.flight.simulator) -> next capture.

A mission is driven like a gymnasium environment: reset() flies to the first coverage stop and
returns what its image shows; step(decision) acts on it (continue, or descend and fly the descent)
and flies on to the next coverage stop, returning its observation, the change of the mission's
objective (sim.core.objective: the fused map's field mIoU by default) and whether the route is done. run(policy) is that loop
with a rule deciding, and learning online from each descent when the rule does. A learned
planner, a notebook or sim.envs drive step() themselves.

Mission time is the simulation clock of the flown physics: flight, plus hover while each image
is segmented and while each decision is made (measured compute, or a fixed latency for
reproducible runs).
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from dataclasses import field as dataclass_field
from pathlib import Path
from typing import Callable, Iterator, NamedTuple, Sequence

import numpy as np

from perception.field_map import FieldMap
from perception.fusion import BayesFusion
from perception.inference import DeviceUnavailable, Segmenter
from perception.metrics import evaluate
from perception.regions import observe_region, region_summary
from perception.validation_curve import levels_that_do_not_pay
from perception.weights import load_metadata, weights_bands, weights_for_bands
from planner.coverage import coverage_plan
from planner.decision import Decision
from planner.route import COVERAGE, Descent, Route, Stop
from planner.rule import DescentOutcome, Rule
from sim.core.capture import Capture
from sim.core.field import Field
from sim.core.geometry import OrientedRect, Rect
from sim.core.objective import objective_score
from sim.core.pose import Pose
from sim.core.process import process_age_s
from sim.core.summary import RegionSummary
from sim.flight.sensors import SensorNoise
from sim.flight.simulator import CAPTURE_TOLERANCE_M, FlightDiverged, FlightSim, LegResult
from sim.flight.wind import WindParams
from sim.mission.config import ConfigError, MissionConfig
from sim.mission.observers import MissionObserver
from sim.mission.offline_init import (
    Initialisation,
    bayes_fusion,
    check_has_ground_truth,
    initialisation_data,
    initialise_strategy,
)
from sim.mission.records import Compute, DescentRecord, ImageRecord, MissionResult, StageClock
from sim.mission.resolutions import resolutions
from sim.mission.results import score_map
from sim.world.field_io import resolve_field
from sim.world.world import World

FLIGHT_STAGE = "during the flight"


def decision_row(decision: Decision) -> dict:
    """A decision as results.json keeps it: descend, the altitude and the rule's reasons (gains,
    prices; numpy values become plain ones when written, sim.core.io.finite_or_none)."""
    return {"descend": decision.descend, "altitude_m": decision.altitude_m, **decision.details}


@dataclass(frozen=True)
class Observation:
    """What the mission shows a policy at a decision point: the h_max coverage stop just reached."""

    record: ImageRecord  # the image taken there: pose, GSD, class shares, uncertainty, image mIoU
    region: Rect | OrientedRect  # the ground the decision is about (the stop's footprint, turned by its yaw)
    region_index: int  # which coverage stop, 0 .. coverage_stops - 1, in the order flown
    coverage_stops: int
    chained_altitude: float | None  # chain mode: the altitude chosen for the previous region of the row
    time_s: float  # mission time so far
    objective: float  # the mission's objective of the fused map so far (unseen cells count as wrong)
    capture: Capture  # the image and its ground truth
    prediction: np.ndarray
    confidence: np.ndarray
    done: bool = False

    @property
    def summary(self) -> RegionSummary:
        return self.record.summary


class Step(NamedTuple):
    observation: Observation
    reward: float  # the change of the objective over the step
    done: bool
    info: dict


@dataclass
class _Loaded:
    """What every episode of a mission shares: the fields, the network, the rule's initialisation."""

    field: Field
    init_field: Field | None
    segmenter: Segmenter
    initialisation: Initialisation | None
    fusion: BayesFusion | None
    startup: StageClock


@dataclass
class _Episode:
    """One flight of the mission: the stages and what they have produced so far."""

    world: World
    flight: FlightSim
    rule: Rule | None
    route: Route
    stops: Iterator[Stop]
    field_map: FieldMap
    coverage_stops: int
    clock: StageClock
    wall0: float
    images: list[ImageRecord] = dataclass_field(default_factory=list)
    decisions: dict[int, dict] = dataclass_field(default_factory=dict)  # image index -> decision and its reasons
    descents: list[DescentRecord] = dataclass_field(default_factory=list)
    coverage_seen: int = 0
    first_waypoint_s: float | None = None  # process age when the first waypoint was reached
    at: Observation | None = None  # the decision point the vehicle is at
    stop: Stop | None = None  # its stop on the route
    status: str = "completed"
    renderer: str = ""


class Mission:
    """Conductor of one mission: Mission(config).run(), or reset() and step() from outside."""

    def __init__(self, config: MissionConfig, observers: Sequence[MissionObserver] = (),
                 progress: Callable[[int, int], None] | None = None, log: Callable[[str], None] | None = None) -> None:
        if not isinstance(config, MissionConfig):
            raise ValueError(f"Mission needs a MissionConfig, got {type(config).__name__}")
        self.config = config
        self.observers = list(observers)
        self.progress = progress
        self.log = log or (lambda msg: None)
        self.stage = "while loading the fields"  # where the mission is, for a message when it is interrupted
        self.learner: Rule | None = None  # told of each flown descent, and hovered for (run() sets the deciding rule)
        self._loaded: _Loaded | None = None
        self._episode: _Episode | None = None

    # ------------------------------------------------------------------ the loop
    def run(self, policy: Rule | None = None) -> MissionResult:
        """Fly the whole route, `policy` (default: the configured strategy's rule) deciding at
        every coverage stop and learning from every descent; then score."""
        try:
            obs = self.reset()
            rule = policy if policy is not None else self._episode.rule
            self.learner = rule
            while not obs.done:
                decision, planning_s = None, 0.0
                if rule is not None:
                    with self._episode.clock("decision"), Compute(threads=1) as compute:
                        decision = rule.decide(obs.summary, obs.chained_altitude)
                    planning_s = compute.network_s
                obs = self.step(decision, planning_s).observation
        finally:
            self.close()
        return self.result()

    def reset(self, seed: int | None = None) -> Observation:
        """A fresh flight (world, vehicle, route, map, rule fitted anew) to the first coverage stop;
        `seed` re-seeds the flight's gusts and sensor noise (default: the config's seed)."""
        self.start(seed)
        obs = self._advance(None)
        if obs is None:
            raise ValueError(f"--field {self._loaded.field.name}: the coverage plan has no stop")
        return obs

    def start(self, seed: int | None = None) -> None:
        """A fresh flight on the ground, nothing flown yet: reset() then flies the route, visit()
        flies wherever a free planner says (sim.envs' FreeSurvey)."""
        self.close()
        loaded = self._load()
        self._episode = self._new_episode(loaded, self.config.seed if seed is None else seed)

    def visit(self, pose: Pose) -> ImageRecord:
        """Fly to `pose` (not on the route), capture, segment and fuse there; the image's record."""
        ep = self._require_episode()
        stop = Stop(pose, "visit", ep.route.done)
        leg = self._fly(ep, stop)
        capture = self._capture(ep)
        prediction, confidence, compute = self._segment(ep, capture)
        self._fuse(ep, capture, prediction)
        record = self._record(ep, stop, capture, prediction, confidence, leg, compute)
        self._show(ep, capture, prediction, record)
        return record

    def objective(self) -> float:
        """The mission's objective of the fused map now."""
        return self._objective(self._require_episode())

    @property
    def field_map(self) -> FieldMap:
        return self._require_episode().field_map

    @property
    def time_s(self) -> float:
        """Mission time so far (the flown physics' clock)."""
        return self._require_episode().flight.time_s

    def step(self, decision: Decision | None = None, planning_s: float = 0.0) -> Step:
        """Act at the current coverage stop (None: nothing decided, as a lawnmower; a Decision is
        recorded and its planning time hovered), then fly on to the next coverage stop."""
        ep = self._require_episode()
        if ep.at is None or ep.at.done:
            raise ValueError("Mission.step: the mission is done; call reset() to fly again")
        before = ep.at.objective
        if decision is not None:
            self._act(ep, decision, planning_s)
        obs = self._advance(ep.at)
        done = obs.done
        return Step(obs, obs.objective - before, done, {"time_s": obs.time_s, "images": len(ep.images),
                                                        "descents": len(ep.descents)})

    def result(self) -> MissionResult:
        """What the mission produced so far (the whole mission after run())."""
        ep, loaded = self._require_episode(), self._loaded
        return MissionResult(
            config=self.config, field=loaded.field, status=ep.status, images=ep.images, descents=ep.descents,
            legs=list(ep.flight.legs), field_map=ep.field_map, flight=ep.flight, renderer=ep.renderer,
            init=loaded.initialisation.info if loaded.initialisation is not None else {},
            wall_s=time.perf_counter() - ep.wall0,
            scores=score_map(ep.field_map, loaded.field, self.config.eval_region_m, self.config.objective),
            stage_wall_s={**loaded.startup.totals(), **ep.clock.totals()},
            first_waypoint_s=ep.first_waypoint_s, decisions=ep.decisions,
            precision=loaded.segmenter.precision, precision_reason=loaded.segmenter.precision_reason,
            device=loaded.segmenter.device,
            context_pass=loaded.segmenter.context.describe() if loaded.segmenter.context is not None else "off",
        )

    def close(self) -> None:
        """Release the episode's world (its PyBullet client); the loaded fields and network stay."""
        if self._episode is not None and self._episode.world.connected:
            self._episode.renderer = self._episode.world.renderer
            self._episode.world.close()

    # ------------------------------------------------------------------ building
    def _load(self) -> _Loaded:
        """The fields, the network and the rule's initialisation: once per Mission."""
        if self._loaded is not None:
            return self._loaded
        cfg = self.config
        startup = StageClock()  # the start-up's parts, reported beside the loop's stages
        self.stage = "while loading the fields"
        with startup("start-up: fields"):
            field = resolve_field(cfg.field_spec, cache_dir=cfg.cache_dir)
            cfg.check_resolvable(field, "--field")
            cfg.check_field(field, "--field", cfg.plan_altitude)
            cfg.check_eval_region(field)
            init_field = self._init_field()
        self.stage = "while loading the network"
        with startup("start-up: network"):
            try:
                segmenter = Segmenter(self._weights_for(field, init_field), precision=cfg.precision,
                                      forced_by="--precision", device=cfg.device, cache_dir=cfg.cache_dir,
                                      context_pass=cfg.context_pass)
            except DeviceUnavailable as exc:
                raise ConfigError("device", str(exc)) from None
        if cfg.adaptive:
            for check in levels_that_do_not_pay(segmenter.metadata, cfg.levels.gsd_cm, segmenter.context is not None):
                self.log(f"warning: the network's validation curve does not rise at {check.describe()}; "
                         "a descent to that level is not expected to pay")
        self.stage = "during the offline initialisation"
        initialisation = fusion = None
        with startup("start-up: initialisation"):
            if cfg.adaptive:
                initialisation = initialise_strategy(cfg, init_field, segmenter, self.log)
            if cfg.fusion == "bayes":
                data = initialisation.data if initialisation is not None else initialisation_data(
                    init_field, cfg.levels, segmenter, cfg.renderer, cfg.cache_dir)[0]
                fusion = bayes_fusion(data)
        with startup("start-up: warm-up"):
            segmenter.warmup(cfg.camera_model.image_height_px, cfg.camera_model.image_width_px,  # not charged to the mission
                             gsds_m=[g / 100.0 for g in cfg.levels.gsd_cm])
        self._loaded = _Loaded(field, init_field, segmenter, initialisation, fusion, startup)
        return self._loaded

    def _new_episode(self, loaded: _Loaded, seed: int) -> _Episode:
        cfg, field = self.config, loaded.field
        self.stage = "while building the world"
        clock = StageClock()
        rule = loaded.initialisation.fitted_rule() if loaded.initialisation is not None else None
        with clock("start-up: world"):
            coverage = coverage_plan(cfg.camera_model, field.data_mask, cfg.plan_altitude, margin_m=CAPTURE_TOLERANCE_M,
                                     direction_deg=cfg.sweep_direction_deg(field))
            route = Route(coverage, cfg.camera_model, within=field.rect, data=field.data_mask,
                          chain=rule is not None and rule.chain)
            field_map = FieldMap.for_field(field, cfg.map_cell_m, loaded.fusion, resolutions(cfg))
            world = World(field, renderer=cfg.renderer, cache_dir=cfg.cache_dir)
            first = coverage[0]
            home = (min(max(first.x, 0.0), field.width_m), min(max(first.y, 0.0), field.height_m))
            wind = None if cfg.wind_mps == 0 else WindParams(cfg.wind_mps, cfg.wind_from_deg, seed=seed)
            noise = SensorNoise.rtk(seed=seed + 1) if cfg.sensor_noise == "rtk" else None
            flight = FlightSim(client=world.client, params=cfg.profile.params, limits=cfg.limits, home=home,
                               telemetry_rate_hz=cfg.telemetry_rate_hz, wind=wind, sensor_noise=noise)
        ep = _Episode(world, flight, rule, route, iter(route), field_map, len(coverage), clock, time.perf_counter(),
                      renderer=world.renderer)
        if self.observers:
            flight.sample_hook = self._on_flight_sample
            for obs in self.observers:
                obs.on_start(world.client, field, field_map, f"{cfg.strategy} on {field.name}")
        if self.progress is not None:
            self.progress(0, len(route))
        self.stage = FLIGHT_STAGE
        self.log(f"flying {len(coverage)} waypoints at {cfg.plan_altitude:.2f} m over {field.name} ({cfg.strategy})")
        return ep

    def _on_flight_sample(self, t: float, position, quaternion) -> None:
        for obs in self.observers:
            obs.on_flight_sample(t, position, quaternion)

    def _init_field(self) -> Field | None:
        """The labelled init field (checked before anything expensive is loaded); None for a lawnmower
        fused by the finest image (it learns nothing from an init field)."""
        cfg = self.config
        if not cfg.adaptive and cfg.fusion != "bayes":
            return None
        init_field = resolve_field(cfg.init_field, cache_dir=cfg.cache_dir)
        check_has_ground_truth(init_field, f"--init-field {cfg.init_field}")
        cfg.check_resolvable(init_field, "--init-field")
        cfg.check_field(init_field, "--init-field", cfg.levels.h_min)  # the price of time plans it at h_min
        return init_field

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

    def _require_episode(self) -> _Episode:
        if self._episode is None:
            raise ValueError("Mission: call reset() (or run()) first")
        return self._episode

    # ------------------------------------------------------------------ the stages
    def _advance(self, at: Observation | None) -> Observation | None:
        """Fly stop after stop (the stages of the data path at each) to the next coverage stop;
        past the last stop, the last observation again, marked done."""
        ep = self._episode
        try:
            for stop in ep.stops:
                leg = self._fly(ep, stop)
                capture = self._capture(ep)
                prediction, confidence, compute = self._segment(ep, capture)
                self._fuse(ep, capture, prediction)
                record = self._record(ep, stop, capture, prediction, confidence, leg, compute)
                self._show(ep, capture, prediction, record)
                if self.progress is not None:
                    self.progress(ep.route.done, len(ep.route))
                if stop.kind == COVERAGE:
                    ep.stop, ep.at = stop, self._observe(ep, stop, record, capture, prediction, confidence)
                    ep.coverage_seen += 1
                    return ep.at
                self._descent_stop(ep, stop, (capture, prediction, confidence))
        except FlightDiverged as exc:
            if at is None and ep.at is None:
                raise
            ep.status = f"diverged: {exc.reason}"
            self.log(f"mission stopped: {ep.status}")
            at = ep.at
        if at is None:
            return None
        ep.at = dataclasses.replace(at, time_s=ep.flight.time_s, objective=self._objective(ep), done=True)
        return ep.at

    def _observe(self, ep: _Episode, stop: Stop, record: ImageRecord, capture: Capture, prediction: np.ndarray,
                 confidence: np.ndarray) -> Observation:
        return Observation(record, ep.route.region(stop), ep.coverage_seen, ep.coverage_stops,
                           ep.route.chain_context(stop), ep.flight.time_s, self._objective(ep),
                           capture, prediction, confidence)

    def _objective(self, ep: _Episode) -> float:
        """The mission's objective of the fused map now (sim.core.objective)."""
        return objective_score(ep.field_map.confusion_, self.config.objective)

    def _fly(self, ep: _Episode, stop: Stop) -> LegResult:
        with ep.clock("flight"):
            leg = ep.flight.fly_to(stop.pose)
        if ep.first_waypoint_s is None:
            ep.first_waypoint_s = process_age_s()
        return leg

    def _capture(self, ep: _Episode) -> Capture:
        """The image at the pose the vehicle actually holds, with its ground truth."""
        with ep.clock("capture"):
            return ep.world.capture(self.config.camera_model, ep.flight.pose(), time_s=ep.flight.time_s)

    def _segment(self, ep: _Episode, capture: Capture) -> tuple[np.ndarray, np.ndarray, Compute]:
        """The network's labels and confidences for the image; the vehicle hovers while it runs."""
        segmenter = self._loaded.segmenter
        if capture.bands != segmenter.bands:
            raise ValueError(f"capture bands {capture.bands} differ from the network's {segmenter.bands}")
        with ep.clock("segmentation"), Compute(segmenter.max_threads) as compute:
            prediction, confidence = segmenter.segment_with_confidence(capture.rgb, gsd_m=capture.gsd_m)
        with ep.clock("flight"):
            ep.flight.hover(self._latency(compute.network_s), "segmentation")
        return prediction, confidence, compute

    def _fuse(self, ep: _Episode, capture: Capture, prediction: np.ndarray) -> None:
        with ep.clock("map fusion"):
            ep.field_map.add_capture(capture, prediction)

    def _record(self, ep: _Episode, stop: Stop, capture: Capture, prediction: np.ndarray, confidence: np.ndarray,
                leg: LegResult, compute: Compute) -> ImageRecord:
        """The image's row: where and when, what it shows of the stop's footprint, its image mIoU."""
        with ep.clock("region statistics"):
            summary = region_summary(capture, prediction, confidence, self._loaded.field, ep.route.region(stop))
        with ep.clock("evaluation"):
            miou = evaluate(capture.labels, prediction).miou
        record = ImageRecord(
            index=len(ep.images), kind=stop.kind, time_s=capture.time_s, pose=capture.pose,
            gsd_cm=100.0 * capture.gsd_m, sigma=summary.sigma, crop=summary.crop, weed=summary.weed,
            uncertainty=summary.uncertainty, miou=miou, segment_s=compute.wall_s,
            compute_s=self._latency(compute.network_s), leg_flown_s=leg.flown_s, leg_ruckig_s=leg.ruckig_duration_s,
            capture_speed_mps=leg.capture_speed_mps,
        )
        ep.images.append(record)
        return record

    def _show(self, ep: _Episode, capture: Capture, prediction: np.ndarray, record: ImageRecord) -> None:
        if self.observers:
            with ep.clock("video"):
                for obs in self.observers:
                    obs.on_capture(capture, prediction, ep.field_map, record)

    def _act(self, ep: _Episode, decision: Decision, planning_s: float) -> None:
        """At a coverage stop: record the decision, insert a descent if it is one, and hover for
        the time the decision took."""
        record = ep.at.record
        ep.decisions[record.index] = decision_row(decision)
        if decision.descend:
            ep.route.descend(ep.stop, decision.altitude_m, record.index, record.sigma)
        with ep.clock("flight"):
            ep.flight.hover(self._latency(planning_s), "planning")

    def _descent_stop(self, ep: _Episode, stop: Stop, observation: tuple) -> None:
        """A descent's stop: keep what it saw; at its last stop, learn from what the descent revealed
        (the parent region's summary at h'), hovering for the time learning takes."""
        finished = ep.route.observe(stop, observation)
        if finished is None:
            return
        with ep.clock("decision"), Compute(threads=1) as compute:
            self._learn(ep, finished)
        if self.learner is not None:
            with ep.clock("flight"):
                ep.flight.hover(self._latency(compute.network_s), "planning")

    def _learn(self, ep: _Episode, descent: Descent) -> None:
        captures, predictions, confidences = zip(*descent.observations)
        seen = observe_region(list(captures), list(predictions), self._loaded.field, descent.region,
                              confidences=list(confidences))
        at_hmax = ep.images[descent.parent_image].summary
        learned = False
        if self.learner is not None:
            self.learner.partial_fit(DescentOutcome(at_hmax, seen.summary, descent.altitude_m))
            learned = self.learner.learns_online
        ep.descents.append(DescentRecord(
            descent.parent_image, descent.altitude_m, 100.0 * self.config.camera_model.gsd(descent.altitude_m),
            descent.stops, descent.sigma_hmax, seen.sigma, learned))

    def _latency(self, measured_s: float) -> float:
        return measured_s if self.config.compute_time_s is None else self.config.compute_time_s
