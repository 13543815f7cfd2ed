"""The replay fidelity: every capture a survey's action space can reach, flown, rendered and
segmented once, then replayed with no physics, rendering or network.

A ReplayCache of a mission configuration holds, from missions flown by the full simulator:
- the h_max lawnmower: each coverage stop's image (its prediction, where it lies in the field,
  its GSD, pose, region summary) and each leg's flown duration;
- for every lower level k, a mission that descends at every coverage stop to k: each stop's
  descent images and the flown durations of the legs into, through and out of the descent;
- the atoms of all these images (perception.replay_map), so that fusing any subset of them in
  flight order gives the fused map's confusion exactly as FieldMap would.
An episode's mission time is then the sum of the flown legs it takes plus the compute hovers
(the configuration's fixed compute time at every image and decision); its objective is the
replayed map's. What replay leaves out is how a leg's start state (a few cm and cm/s off rest)
and a capture's pose (a few cm off the waypoint) differ between the cache's flights and a new
one: the agreement with flown missions is measured (sim.bench.replay, README).

The cache is built once per (field, network, camera, levels, vehicle, compute time, renderer,
map cell) and stored under the cache folder; the flights can be flown as Ray tasks.
"""
from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from perception.replay_map import AtomMap, ReplayImage
from planner.decision import Decision
from planner.rule import Rule
from sim.core.io import atomic_dir, cache_dir as core_cache_dir, content_key
from sim.core.objective import objective_score
from sim.core.summary import RegionSummary
from sim.mission.config import MissionConfig
from sim.mission.observers import MissionObserver
from sim.mission.resolutions import resolutions

CACHE_VERSION = 2  # 2: images fused at their level's resolution


def check_replayable(config: MissionConfig) -> None:
    """Replay needs missions that repeat: calm air, exact state, a fixed compute time, finest-GSD fusion."""
    problems = []
    if config.wind_mps != 0 or config.sensor_noise != "none":
        problems.append("calm air and exact state (wind_mps 0, sensor_noise none)")
    if config.compute_time_s is None:
        problems.append("a fixed compute time (compute_time_s)")
    if config.fusion != "finest":
        problems.append("fusion finest")
    if problems:
        raise ValueError(f"fidelity replay needs {' and '.join(problems)}")


@dataclass(frozen=True)
class CachedImage:
    """One capture as a replay needs it."""

    labels: np.ndarray
    image_to_field: np.ndarray
    gsd_m: float
    pose: tuple[float, float, float, float]
    summary: tuple[float, float, float]  # crop, weed, uncertainty over the stop's region
    leg_s: float  # flown duration of the leg that arrived here
    ruckig_s: float = 0.0  # that leg's reference duration (Ruckig)
    rgb: np.ndarray | None = None  # kept for the coverage images only (obs_image)


class Recorder(MissionObserver):
    """Keeps every capture of a flown mission, in flight order."""

    def __init__(self, keep_rgb: bool) -> None:
        self.keep_rgb = keep_rgb
        self.images: list[tuple[str, CachedImage]] = []

    def on_capture(self, capture, prediction, field_map, record) -> None:
        rgb = capture.rgb.copy() if (self.keep_rgb and record.kind == "coverage") else None
        self.images.append((record.kind, CachedImage(
            prediction.copy(), np.asarray(capture.image_to_field, float), float(capture.gsd_m),
            (record.pose.x, record.pose.y, record.pose.z, record.pose.yaw), (record.crop, record.weed, record.uncertainty),
            float(record.leg_flown_s), float(record.leg_ruckig_s), rgb)))


class DescendEverywhere(Rule):
    """The cache's policy: descend to one altitude at every coverage stop."""

    def __init__(self, *, altitude_m: float = 1.0) -> None:
        self.altitude_m = altitude_m

    def fit(self, init=None, context=None) -> "DescendEverywhere":
        self.fitted_ = True
        return self

    def decide(self, summary, chained_altitude=None) -> Decision:
        return Decision(True, self.altitude_m, {"reason": "replay cache"})


def fly_for_cache(config: MissionConfig, level: int | None, lawnmower: bool = False) -> list[tuple[str, CachedImage]]:
    """The captures of the h_max lawnmower (level None), of descending everywhere to `level`, or
    (lawnmower=True) of the lawnmower at `level`."""
    from sim.mission.conductor import Mission

    if lawnmower:
        recorder = Recorder(keep_rgb=False)
        gsd = config.levels.gsd_cm[level]
        Mission(config.replace(strategy="lawnmower", lawnmower_gsd_cm=gsd), observers=[recorder]).run()
        return recorder.images
    recorder = Recorder(keep_rgb=level is None)
    if level is None:
        Mission(config.replace(strategy="lawnmower", lawnmower_gsd_cm=None), observers=[recorder]).run()
    else:
        mission = Mission(config.replace(strategy="lawnmower", lawnmower_gsd_cm=None), observers=[recorder])
        mission.run(policy=DescendEverywhere(altitude_m=config.levels.altitudes_m[level]).fit())
    return recorder.images


@dataclass
class ReplayCache:
    """Every reachable capture of one mission configuration (see the module docstring)."""

    config: MissionConfig
    coverage: list[CachedImage]  # per coverage stop
    descents: list[list[list[CachedImage]]]  # [stop][level below h_max] -> the descent's images
    exit_leg_s: list[list[float]]  # [stop][level] -> the leg from the descent's last image to the next stop
    atoms: AtomMap | None = None
    image_index: dict = field(default_factory=dict)  # ("c", stop) or ("d", stop, level, j) -> atom-map image index
    build_s: float = 0.0

    @property
    def stops(self) -> int:
        return len(self.coverage)

    @property
    def levels(self) -> int:
        """Levels below h_max (the descent choices)."""
        return len(self.config.levels) - 1

    # ------------------------------------------------------------------ building
    @classmethod
    def build(cls, config: MissionConfig, grid_shape: tuple[int, int], workers: int = 1,
              log: Callable[[str], None] = lambda m: None) -> "ReplayCache":
        """Fly the h_max lawnmower and one descend-everywhere mission per lower level, then find the atoms."""
        check_replayable(config)
        t0 = time.perf_counter()
        jobs = [None, *range(len(config.levels) - 1)]
        log(f"replay cache: flying {len(jobs)} missions over {config.field_spec}")
        flown = _fly_all(config, jobs, workers)
        survey = [img for kind, img in flown[0] if kind == "coverage"]
        descents = [[[] for _ in jobs[1:]] for _ in survey]
        exits = [[0.0 for _ in jobs[1:]] for _ in survey]
        for k, images in enumerate(flown[1:]):
            stop = -1
            for kind, img in images:
                if kind == "coverage":
                    if stop >= 0:
                        exits[stop][k] = img.leg_s
                    stop += 1
                else:
                    descents[stop][k].append(img)
        cache = cls(config, survey, descents, exits)
        cache.build_atoms(grid_shape)
        cache.build_s = time.perf_counter() - t0
        return cache

    def build_atoms(self, grid_shape: tuple[int, int]) -> None:
        images, index = [], {}
        for i, img in enumerate(self.coverage):
            index[("c", i)] = len(images)
            images.append(img)
            for k, descent in enumerate(self.descents[i]):
                for j, d in enumerate(descent):
                    index[("d", i, k, j)] = len(images)
                    images.append(d)
        self.atoms = _atom_map(self.config, images, grid_shape)
        self.image_index = index

    # ------------------------------------------------------------------ storage
    @staticmethod
    def key(config: MissionConfig, grid_shape: tuple[int, int]) -> str:
        """What the cache depends on: everything that changes a capture, a leg or the map."""
        from perception.context_pass import resolve as resolve_context_pass
        from perception.weights import load_metadata, weights_for_bands
        from sim.core.io import file_digest
        from sim.world.field_io import resolve_field

        field_ = resolve_field(config.field_spec, cache_dir=config.cache_dir)
        weights = config.weights if config.weights is not None else weights_for_bands(field_.bands)
        relevant = {k: v for k, v in config.to_dict().items() if k in (
            "gsd_levels_cm", "camera", "vehicle", "compute_time_s", "renderer", "map_cell_m", "precision", "seed")}
        context = resolve_context_pass(config.context_pass, load_metadata(weights), str(weights))  # as the Segmenter will
        return content_key({"version": CACHE_VERSION, "field": field_.digest, "labels": field_.labels.shape,
                            "weights": file_digest(weights), "context": context.to_record() if context else None,
                            "grid": list(grid_shape), **relevant})

    @classmethod
    def load_or_build(cls, config: MissionConfig, grid_shape: tuple[int, int], workers: int = 1,
                      log: Callable[[str], None] = lambda m: None) -> "ReplayCache":
        """The cache from disk, or built (and stored) on first use."""
        check_replayable(config)
        folder = _cache_folder(config, "adaptive", grid_shape)
        if (folder / "cache.json").is_file():
            try:
                return cls.load(folder, config)
            except (ValueError, KeyError, OSError):
                pass  # stale or damaged: build again
        cache = cls.build(config, grid_shape, workers, log)
        cache.save(folder)
        return cache

    def save(self, folder: Path) -> None:
        meta = {"stops": self.stops, "levels": self.levels, "build_s": self.build_s,
                "exit_leg_s": self.exit_leg_s, "descent_images": [[len(d) for d in per] for per in self.descents],
                "image_index": [[list(k), v] for k, v in self.image_index.items()]}
        _save(folder, meta, dict(self._named_images()), self.atoms)

    @classmethod
    def load(cls, folder: Path, config: MissionConfig) -> "ReplayCache":
        meta, image, atoms = _load(folder)
        coverage = [image(f"c{i}") for i in range(meta["stops"])]
        descents = [[[image(f"d{i}_{k}_{j}") for j in range(n)] for k, n in enumerate(per)]
                    for i, per in enumerate(meta["descent_images"])]
        index = {tuple(k): v for k, v in meta["image_index"]}
        return cls(config, coverage, descents, meta["exit_leg_s"], atoms, index, meta["build_s"])

    def _named_images(self):
        for i, img in enumerate(self.coverage):
            yield f"c{i}", img
            for k, descent in enumerate(self.descents[i]):
                for j, d in enumerate(descent):
                    yield f"d{i}_{k}_{j}", d


def _fly_all(config: MissionConfig, jobs: list, workers: int, lawnmower: bool = False) -> list:
    """Each cache mission, in this process or as Ray tasks."""
    if workers > 1:
        try:
            import ray
        except ImportError:
            ray = None
        if ray is not None:
            if not ray.is_initialized():
                ray.init(include_dashboard=False, log_to_driver=False)
            remote = ray.remote(num_cpus=1)(fly_for_cache)
            return ray.get([remote.remote(config, job, lawnmower) for job in jobs])
    return [fly_for_cache(config, job, lawnmower) for job in jobs]


def _cache_folder(config: MissionConfig, kind: str, grid_shape: tuple[int, int]) -> Path:
    return core_cache_dir(config.cache_dir) / "replay" / f"{kind}-{ReplayCache.key(config, grid_shape)}"


def _save(folder: Path, meta: dict, images: dict[str, CachedImage], atoms: AtomMap) -> None:
    """A cache folder, written as a whole: cache.json and arrays.npz (images and atoms)."""
    arrays: dict[str, np.ndarray] = {}
    for name, img in images.items():
        for key, value in dataclasses.asdict(img).items():
            if value is not None:
                arrays[f"{name}/{key}"] = np.asarray(value)
    arrays.update({"atoms/gsd": atoms.gsd, "atoms/truth_counts": atoms.truth_counts, "atoms/atom_grid": atoms.atom_grid,
                   "atoms/lengths": np.array([len(x) for x in atoms.atoms]), "atoms/ids": np.concatenate(atoms.atoms),
                   "atoms/contrib": np.concatenate(atoms.contributions)})
    meta = {**meta, "grid_cells": atoms.grid_cells, "version": CACHE_VERSION}
    with atomic_dir(folder, replace=True) as tmp:
        np.savez(tmp / "arrays.npz", **arrays)
        (tmp / "cache.json").write_text(json.dumps(meta))


def _load(folder: Path):
    """(meta, image(name) -> CachedImage, AtomMap) of a cache folder."""
    meta = json.loads((folder / "cache.json").read_text())
    if meta.get("version") != CACHE_VERSION:
        raise ValueError("replay cache of another version")
    with np.load(folder / "arrays.npz") as z:
        data = {k: z[k] for k in z.files}

    def image(name: str) -> CachedImage:
        return CachedImage(data[f"{name}/labels"], data[f"{name}/image_to_field"], float(data[f"{name}/gsd_m"]),
                           tuple(data[f"{name}/pose"].tolist()), tuple(data[f"{name}/summary"].tolist()),
                           float(data[f"{name}/leg_s"]), float(data[f"{name}/ruckig_s"]), data.get(f"{name}/rgb"))

    bounds = np.concatenate([[0], np.cumsum(data["atoms/lengths"])])
    ids, contrib = data["atoms/ids"], data["atoms/contrib"]
    atoms = AtomMap([ids[a:b] for a, b in zip(bounds, bounds[1:])], [contrib[a:b] for a, b in zip(bounds, bounds[1:])],
                    data["atoms/gsd"], data["atoms/truth_counts"], data["atoms/atom_grid"], meta["grid_cells"])
    return meta, image, atoms


def _atom_map(config: MissionConfig, images: list[CachedImage], grid_shape: tuple[int, int]) -> AtomMap:
    from perception.field_map import FieldMap
    from sim.world.field_io import resolve_field

    field_ = resolve_field(config.field_spec, cache_dir=config.cache_dir)
    fmap = FieldMap.for_field(field_, config.map_cell_m)
    return AtomMap.build([ReplayImage(im.labels, im.image_to_field, im.gsd_m) for im in images], fmap.truth,
                         fmap.cell_px, grid_shape, levels_m=resolutions(config))


@dataclass
class LatticeCache:
    """Every lattice waypoint of FreeSurvey imaged once (the lawnmower of every level, coarsest first)."""

    config: MissionConfig
    coverage: list[CachedImage]  # in lattice order
    atoms: AtomMap
    takeoff_s: float  # flown: take-off to the first waypoint of the coarsest level
    settle_s: float  # median flown minus Ruckig duration of the cached legs
    coarsest_lawnmower_s: float
    build_s: float = 0.0

    @property
    def images(self) -> int:
        return len(self.coverage)

    @classmethod
    def build(cls, config: MissionConfig, grid_shape: tuple[int, int], workers: int = 1) -> "LatticeCache":
        check_replayable(config)
        t0 = time.perf_counter()
        levels = list(reversed(range(len(config.levels))))
        flown = _fly_all(config, levels, workers, lawnmower=True)
        images = [img for per in flown for _, img in per]
        legs = [img.leg_s - img.ruckig_s for per in flown for img in [i for _, i in per][1:]]
        coarsest = [img for _, img in flown[0]]
        lm_s = sum(img.leg_s for img in coarsest) + len(coarsest) * float(config.compute_time_s)
        atoms = _atom_map(config, images, grid_shape)
        return cls(config, images, atoms, coarsest[0].leg_s, float(np.median(legs)) if legs else 0.0, lm_s,
                   time.perf_counter() - t0)

    @classmethod
    def load_or_build(cls, config: MissionConfig, grid_shape: tuple[int, int], workers: int = 1) -> "LatticeCache":
        check_replayable(config)
        folder = _cache_folder(config, "lattice", grid_shape)
        if (folder / "cache.json").is_file():
            try:
                meta, image, atoms = _load(folder)
                return cls(config, [image(f"p{i}") for i in range(meta["images"])], atoms, meta["takeoff_s"],
                           meta["settle_s"], meta["coarsest_lawnmower_s"], meta["build_s"])
            except (ValueError, KeyError, OSError):
                pass
        cache = cls.build(config, grid_shape, workers)
        _save(folder, {"images": cache.images, "takeoff_s": cache.takeoff_s, "settle_s": cache.settle_s,
                       "coarsest_lawnmower_s": cache.coarsest_lawnmower_s, "build_s": cache.build_s},
              {f"p{i}": img for i, img in enumerate(cache.coverage)}, atoms=cache.atoms)
        return cache


@dataclass
class ReplayStep:
    """What a replayed stop shows: mirrors sim.mission.conductor.Observation's fields a policy reads."""

    region_index: int
    summary: RegionSummary
    pose: tuple[float, float, float, float]
    time_s: float
    objective: float
    done: bool


class ReplayMission:
    """A mission replayed from its cache: reset() and step(decision) as sim.mission.conductor.Mission,
    with the decision's descent (if any) taken from the cache."""

    def __init__(self, cache: ReplayCache) -> None:
        self.cache = cache
        self.config = cache.config
        self.compute_s = float(self.config.compute_time_s)
        self._altitudes = self.config.levels.lower_than(self.config.levels.h_max)

    def reset(self) -> ReplayStep:
        self.stop = 0
        self.time_s = 0.0
        self.images = 0
        self.descents = 0
        self.decisions: list[int | None] = []
        self.cache.atoms.reset()
        self._capture(self.cache.coverage[0], ("c", 0))
        return self._observation(done=False)

    @property
    def grid_counts(self) -> np.ndarray:
        return self.cache.atoms.grid_counts_

    def objective(self) -> float:
        return objective_score(self.cache.atoms.confusion_, self.config.objective)

    def level_of(self, decision: Decision | None) -> int | None:
        if decision is None or not decision.descend:
            return None
        for k, h in enumerate(self._altitudes):
            if abs(h - decision.altitude_m) < 1e-6:
                return k
        raise ValueError(f"replay: the descent to {decision.altitude_m!r} m is not one of the levels {self._altitudes}")

    def step(self, decision: Decision | None) -> ReplayStep:
        if self.stop >= self.cache.stops:
            raise ValueError("ReplayMission.step: the mission is done; call reset() to replay again")
        level = self.level_of(decision)
        i = self.stop
        if decision is not None:
            self.time_s += self.compute_s  # the planning hover
        self.decisions.append(level)
        if level is not None:
            self.descents += 1
            for j, img in enumerate(self.cache.descents[i][level]):
                self._capture(img, ("d", i, level, j))
        self.stop += 1
        if self.stop >= self.cache.stops:
            return self._observation(done=True)
        nxt = self.cache.coverage[self.stop]
        leg = nxt.leg_s if level is None else self.cache.exit_leg_s[i][level]
        self._capture(nxt, ("c", self.stop), leg_s=leg)
        return self._observation(done=False)

    def _capture(self, img: CachedImage, key: tuple, leg_s: float | None = None) -> None:
        self.time_s += (img.leg_s if leg_s is None else leg_s) + self.compute_s
        self.images += 1
        self.cache.atoms.add(self.cache.image_index[key])

    def _observation(self, done: bool) -> ReplayStep:
        i = min(self.stop, self.cache.stops - 1)
        img = self.cache.coverage[i]
        return ReplayStep(i, RegionSummary(*img.summary), img.pose, self.time_s, self.objective(), done)
