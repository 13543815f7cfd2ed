"""Offline initialisation of the decision function on an init field with ground truth, and the
strategy built from it.

For every h_max region of the init field the camera is placed (nothing is flown: this happens
before the mission, on another field) at the region's waypoint and at every waypoint of the
descent plan at each lower level; the images are rendered by the same World and segmented by
the same network as in the mission, and each level's (sigma, mIoU) over the region goes to
planner.initialisation.  The result is cached per (init field, weights, camera, levels,
renderer); the default init field's data for the shipped weights is also shipped in assets/
(a cold default run need not compute it), found by the same key and rewritten by
`python -m sim offline-init`.
The rule's price of time comes from the same data and the mission's prices (sim.mission.pricing:
descents and lawnmowers priced by planner.timing on the flight's own leg durations).
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from perception.fusion import NUM_CLASSES, BayesFusion
from perception.inference import Segmenter
from perception.regions import observe_region
from planner.altitudes import AltitudeLevels
from planner.coverage import coverage_plan, footprint_rect
from planner.initialisation import InitialisationData, Seen, initialise
from planner.pricing import PricingContext
from planner.registry import make
from planner.rule import Rule
from sim.core.camera import CameraModel
from sim.core.classes import IGNORE
from sim.core.field import Field
from sim.core.geometry import Rect
from sim.core.io import array_digest, atomic_path, content_key
from sim.core.io import cache_dir as core_cache_dir
from sim.core.pose import Pose
from sim.core.resources import assets_dir
from sim.flight.simulator import CAPTURE_TOLERANCE_M
from sim.mission.config import MissionConfig
from sim.mission.pricing import pricing_context
from sim.world.world import World

CACHE_VERSION = 2  # 2: class shares, uncertainty and confusion per region and level


def cache_key(field: Field, weights_id: str, camera: CameraModel, levels: AltitudeLevels, renderer: str) -> str:
    """Hash of everything the initialisation data depends on."""
    payload = {
        "version": CACHE_VERSION,
        "field_rgb": field.digest,
        "field_labels": array_digest(field.labels),
        "gsd_m": field.gsd_m,
        "weights": weights_id,
        "camera": asdict(camera),
        "levels_cm": list(levels.gsd_cm),
        "renderer": renderer,
    }
    return content_key(payload)


def check_has_ground_truth(field: Field, role: str) -> None:
    """An init field must carry labels: I needs ground truth."""
    if not np.any(field.labels != IGNORE):
        raise ValueError(f"{role} {field.name!r} has no ground-truth labels (all pixels are 255): "
                         "the initialisation needs a labelled field")


class RegionObserver:
    """observe(waypoints, gsd) for planner.initialisation: render, segment, pool over the region."""

    def __init__(self, world: World, segmenter: Segmenter, camera: CameraModel, regions: list[Rect]) -> None:
        self.world, self.segmenter, self.camera, self.regions = world, segmenter, camera, regions
        self.images = 0

    def region_of(self, waypoint: Pose) -> Rect:
        """The h_max region whose footprint contains the first waypoint of a plan."""
        for rect in self.regions:
            if rect.contains_point(waypoint.x, waypoint.y, tol=1e-6):
                return rect
        raise ValueError(f"waypoint ({waypoint.x:.2f}, {waypoint.y:.2f}) lies in no h_max region")

    def __call__(self, waypoints: list[Pose], gsd_m: float) -> Seen:
        rect = self.region_of(waypoints[0])
        captures = [self.world.capture(self.camera, w) for w in waypoints]
        # one image at a time: the network is traced for batch 1 already, other batch sizes would each trace again
        labelled = [self.segmenter.segment_with_confidence(c.rgb, gsd_m=c.gsd_m) for c in captures]
        self.images += len(captures)
        obs = observe_region(captures, [p for p, _ in labelled], self.world.field, rect, confidences=[c for _, c in labelled])
        return Seen(obs.summary, obs.miou, tuple(int(v) for v in obs.confusion.ravel()))


def shipped_name(field: Field, key: str) -> str:
    """File name of a shipped initialisation in assets/ (no characters a file system may refuse)."""
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in field.name)
    return f"init-{safe}-{key}.json"


def init_key(field: Field, segmenter: Segmenter, levels: AltitudeLevels, world: World) -> tuple[str, str]:
    """(weights id, cache key) of the initialisation of `field` seen through `world`."""
    weights_id = segmenter.identity
    return weights_id, cache_key(field, weights_id, levels.camera, levels, world.render_id)


def initialisation_data(
    field: Field,
    levels: AltitudeLevels,
    segmenter: Segmenter,
    renderer: str = "auto",
    cache_dir: Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[InitialisationData, bool]:
    """(data, from_cache): the O and I sets of `field`, computed once and cached on disk (or shipped)."""
    check_has_ground_truth(field, "init field")
    camera = levels.camera
    plan = coverage_plan(camera, field.data_mask, levels.h_max, margin_m=CAPTURE_TOLERANCE_M)
    world = World(field, renderer=renderer, cache_dir=cache_dir)
    weights_id, key = init_key(field, segmenter, levels, world)
    cache_file = core_cache_dir(cache_dir) / "init" / f"{field.name}-{key}.json"
    with world:
        for source in (cache_file, assets_dir() / shipped_name(field, key)):
            if source.is_file():
                try:
                    return InitialisationData.load(source), True
                except ValueError:
                    if source == cache_file:
                        cache_file.unlink()  # stale or corrupt cache entry: recompute
        observer = RegionObserver(world, segmenter, camera, [footprint_rect(camera, w) for w in plan])
        data = initialise(levels, plan, observer, field.rect, field.data_mask,
                          meta={"init_field": field.name, "network": weights_id, "images": 0},
                          progress=progress)
        data.meta["images"] = observer.images
    with atomic_path(cache_file) as tmp:
        tmp.write_text(data.to_json())
    return data, False


@dataclass(frozen=True)
class Initialisation:
    """What a mission's decision rule is built from: the init field's data, the mission's prices
    and the unfitted rule (fitted anew for every episode, so nothing learned online carries over)."""

    data: InitialisationData
    context: PricingContext
    prototype: Rule
    info: dict

    def fitted_rule(self) -> Rule:
        return self.prototype.clone().fit(self.data, self.context)


def bayes_fusion(data: InitialisationData) -> BayesFusion:
    """The map's Bayesian fusion: the network's confusion at each level, summed over the init
    field's regions (the images' own pixel counts: every observation is evidence)."""
    if not data.has_confusions:
        raise ValueError("Bayesian fusion needs initialisation data with confusion matrices (a labelled init field)")
    c = NUM_CLASSES
    counts = [sum(np.reshape(r.confusion[k], (c, c + 1)) for r in data.regions) for k in range(len(data.altitudes_m))]
    return BayesFusion.from_confusions([g / 100.0 for g in data.gsd_levels_cm], counts)


def initialise_strategy(config: MissionConfig, init_field: Field, segmenter: Segmenter,
                        log: Callable[[str], None]) -> Initialisation:
    """The mission's rule (config.strategy, with the seed and price scale where it takes them),
    its init field's data and its prices, and a summary for results.json."""
    log(f"initialising the decision function on {init_field.name}")
    t0 = time.perf_counter()
    prototype = make(config.strategy, settings={"random_state": config.seed, "price_scale": config.price_scale,
                                                "objective": config.objective},
                     **dict(config.strategy_options))
    data, cached = initialisation_data(init_field, config.levels, segmenter, config.renderer, config.cache_dir)
    context = pricing_context(config, init_field, len(data.regions), chain=prototype.chain)
    rule = prototype.clone().fit(data, context)
    info = {"field": init_field.name, "spec": config.init_field, "from_cache": cached,
            "regions": len(data.regions), "images": data.meta.get("images"),
            "o_rows": int(len(data.o_rows())), "i_rows": int(len(data.i_rows())),
            "time_price_per_s": getattr(rule, "time_price_per_s_", None),
            "mean_miou_per_level": {f"{g:g}": float(np.nanmean(data.miou_at(k)))
                                    for k, g in enumerate(config.levels.gsd_cm)},
            "wall_s": round(time.perf_counter() - t0, 3)}
    return Initialisation(data, context, prototype, info)
