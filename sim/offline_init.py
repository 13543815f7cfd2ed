"""Offline initialisation of the decision function on an init field with ground truth.

For every h_max region of the init field the camera is placed (nothing is flown: this happens
before the mission, on another field) at the region's waypoint and at every waypoint of the
descent plan at each lower level; the images are rendered by the same World and segmented by
the same network as in the mission, and each level's (sigma, mIoU) over the region goes to
planner.initialisation.  The result is cached per (init field, weights, camera, levels).
"""
from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Callable

import numpy as np

from perception.inference import Segmenter
from planner.altitudes import AltitudeLevels
from sim.core.pose import Pose
from planner.coverage import field_lawnmower, footprint_rect
from sim.core.geometry import Rect
from planner.initialisation import InitialisationData, initialise
from sim.core.io import array_digest, atomic_path, content_key, file_digest
from sim.core.io import cache_dir as core_cache_dir
from sim.core.camera import CameraModel
from sim.core.field import Field
from sim.core.classes import IGNORE
from perception.regions import observe_region
from sim.world.world import World

CACHE_VERSION = 1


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

    def __call__(self, waypoints: list[Pose], gsd_m: float) -> tuple[float, float]:
        rect = self.region_of(waypoints[0])
        captures = [self.world.capture(self.camera, w) for w in waypoints]
        predictions = self.segmenter.segment([c.rgb for c in captures])
        self.images += len(captures)
        obs = observe_region(captures, predictions, self.world.field, rect)
        return obs.sigma, obs.miou


def initialisation_data(
    field: Field,
    levels: AltitudeLevels,
    segmenter: Segmenter,
    renderer: str = "auto",
    cache_dir: Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[InitialisationData, bool]:
    """(data, from_cache): the O and I sets of `field`, computed once and cached on disk."""
    check_has_ground_truth(field, "init field")
    weights_id = file_digest(segmenter.weights_path) if segmenter.weights_path else "in-memory"
    camera = levels.camera
    plan = field_lawnmower(camera, field.width_m, field.height_m, levels.h_max)
    world = World(field, renderer=renderer, cache_dir=cache_dir)
    key = cache_key(field, weights_id, camera, levels, world.renderer)
    cache_file = core_cache_dir(cache_dir) / "init" / f"{field.name}-{key}.json"
    with world:
        if cache_file.is_file():
            try:
                return InitialisationData.load(cache_file), True
            except ValueError:
                cache_file.unlink()  # stale or corrupt cache entry: recompute
        observer = RegionObserver(world, segmenter, camera, [footprint_rect(camera, w) for w in plan])
        data = initialise(levels, field.width_m, field.height_m, observer,
                          meta={"init_field": field.name, "weights_sha256": weights_id, "images": 0},
                          progress=progress)
        data.meta["images"] = observer.images
    with atomic_path(cache_file) as tmp:
        tmp.write_text(data.to_json())
    return data, False
