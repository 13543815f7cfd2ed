"""Offline initialisation of the decision function on an init field with ground truth, and the
strategy built from it.

For every h_max region of the init field the camera is placed (nothing is flown: this happens
before the mission, on another field) at the region's waypoint and at every waypoint of the
descent plan at each lower level; the images are rendered by the same World and segmented by
the same network as in the mission, and each level's (sigma, mIoU) over the region goes to
planner.initialisation.  The result is cached per (init field, weights, camera, levels,
renderer); the default init field's data for the shipped weights is also shipped in assets/
(a cold default run need not compute it), found by the same key and rewritten by
`python -m sim.mission.offline_init`.
The strategy's price of time comes from the same data (see planner.strategies.make_strategy),
with descents and lawnmowers priced by planner.timing on the flight's own leg durations.
"""
from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path
from typing import Callable

import numpy as np

from perception.inference import Segmenter
from perception.regions import observe_region
from planner.altitudes import AltitudeLevels
from planner.coverage import coverage_plan, footprint_rect
from planner.initialisation import InitialisationData, Seen, initialise
from planner.strategies import Strategy, make_strategy, variant_of
from planner.timing import chained_descent_time_s, descent_time_s, opening_descent_time_s, plan_time_s
from sim.core.camera import CameraModel
from sim.core.classes import IGNORE
from sim.core.field import Field
from sim.core.geometry import Rect
from sim.core.io import array_digest, atomic_path, content_key, file_digest
from sim.core.io import cache_dir as core_cache_dir
from sim.core.pose import Pose
from sim.core.resources import assets_dir
from sim.flight.simulator import CAPTURE_TOLERANCE_M
from sim.flight.trajectory import Leg, TrajectoryLimits
from sim.mission.config import NOMINAL_COMPUTE_S, MissionConfig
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
        labelled = [self.segmenter.segment_with_confidence(c.rgb) for c in captures]
        self.images += len(captures)
        obs = observe_region(captures, [p for p, _ in labelled], self.world.field, rect, confidences=[c for _, c in labelled])
        return Seen(obs.summary, obs.miou, tuple(int(v) for v in obs.confusion.ravel()))


def shipped_name(field: Field, key: str) -> str:
    """File name of a shipped initialisation in assets/ (no characters a file system may refuse)."""
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in field.name)
    return f"init-{safe}-{key}.json"


def init_key(field: Field, segmenter: Segmenter, levels: AltitudeLevels, world: World) -> tuple[str, str]:
    """(weights id, cache key) of the initialisation of `field` seen through `world`."""
    weights_id = file_digest(segmenter.weights_path) if segmenter.weights_path else "in-memory"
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
                          meta={"init_field": field.name, "weights_sha256": weights_id, "images": 0},
                          progress=progress)
        data.meta["images"] = observer.images
    with atomic_path(cache_file) as tmp:
        tmp.write_text(data.to_json())
    return data, False


def leg_duration(limits: TrajectoryLimits):
    """The flight's own rest-to-rest leg duration (Ruckig, these limits): what the planner prices with."""
    return lambda a, b: Leg(a, b, 0.0, 0.0, limits).duration_s


def lawnmower_time_s(camera: CameraModel, field: Field, altitude_m: float, leg_s, per_image_s: float) -> float:
    """Mission time of the whole-field lawnmower at altitude_m over the field's data, priced with
    the flight's leg durations (planner.timing) and per_image_s of compute at every image."""
    return plan_time_s(coverage_plan(camera, field.data_mask, altitude_m, margin_m=CAPTURE_TOLERANCE_M), leg_s, per_image_s)


def build_strategy(config: MissionConfig, levels: AltitudeLevels, init_field: Field | None,
                   segmenter: Segmenter, log: Callable[[str], None]) -> tuple[Strategy, dict]:
    """The mission's strategy, initialised offline on `init_field` (None for the lawnmower), and a
    summary of that initialisation for results.json."""
    if init_field is None:
        return make_strategy("lawnmower"), {}
    log(f"initialising the decision function on {init_field.name}")
    t0 = time.perf_counter()
    data, cached = initialisation_data(init_field, levels, segmenter, config.renderer, config.cache_dir)
    per_image = config.compute_time_s if config.compute_time_s is not None else NOMINAL_COMPUTE_S
    camera, leg_s, h_max = config.camera, leg_duration(config.limits), levels.h_max
    n_regions = len(data.regions)
    at_h_max = lawnmower_time_s(camera, init_field, h_max, leg_s, per_image)

    def lawnmower_extra_time_s(h: float) -> float:
        """Extra time per h_max region of covering the init field at h instead of h_max."""
        return (lawnmower_time_s(camera, init_field, h, leg_s, per_image) - at_h_max) / n_regions

    if variant_of(config.strategy).chain:  # a row's first chosen region opens its low pass, the others chain
        opening = lambda h: opening_descent_time_s(camera, leg_s, h_max, h, per_image)  # noqa: E731
        chained = lambda h: chained_descent_time_s(camera, leg_s, h_max, h, per_image)  # noqa: E731
    else:
        opening, chained = (lambda h: descent_time_s(camera, leg_s, h_max, h, per_image)), None
    strategy = make_strategy(
        config.strategy, levels=levels, init_data=data, descent_time_s=opening, chained_time_s=chained,
        lawnmower_extra_time_s=lawnmower_extra_time_s, price_scale=config.price_scale,
        random_state=config.seed,
    )
    info = {"field": init_field.name, "spec": config.init_field, "from_cache": cached,
            "regions": n_regions, "images": data.meta.get("images"),
            "o_rows": int(len(data.o_rows())), "i_rows": int(len(data.i_rows())),
            "time_price_per_s": getattr(getattr(strategy, "rule", None), "time_price_per_s", None),
            "mean_miou_per_level": {f"{g:g}": float(np.nanmean(data.miou_at(k)))
                                    for k, g in enumerate(levels.gsd_cm)},
            "wall_s": round(time.perf_counter() - t0, 3)}
    return strategy, info


MAKE_RUN_LEVELS = "1,1.5,2"
"""The levels `make run` flies (the Makefile's RUN_LEVELS): shipped too, so a cold run need not initialise."""


def main(argv: list[str] | None = None) -> int:
    """Write the default init field's data for the shipped weights into assets/ (for each renderer
    and level set: the paper's levels and those of `make run`)."""
    import argparse

    from perception.weights import weights_for_bands
    from planner.altitudes import altitude_levels, parse_gsd_levels
    from sim.mission.config import DEFAULT_GSD_LEVELS_CM, DEFAULT_INIT_FIELD_SPEC
    from sim.world.field_io import resolve_field

    ap = argparse.ArgumentParser(prog="python -m sim.mission.offline_init", description=main.__doc__)
    ap.add_argument("--init-field", default=DEFAULT_INIT_FIELD_SPEC)
    ap.add_argument("--renderers", default="egl,tiny", help="comma separated (default egl,tiny)")
    ap.add_argument("--gsd-levels", action="append", default=None,
                    help="a level set in cm/px, comma separated; repeat for several (default: "
                         f"{','.join(f'{g:g}' for g in DEFAULT_GSD_LEVELS_CM)} and {MAKE_RUN_LEVELS})")
    ap.add_argument("--out", type=Path, default=assets_dir(), help="folder to write to (default: the assets)")
    args = ap.parse_args(argv)
    try:  # every level set, before anything loads
        level_sets = [altitude_levels(CameraModel(), parse_gsd_levels(text))
                      for text in args.gsd_levels or [",".join(f"{g:g}" for g in DEFAULT_GSD_LEVELS_CM), MAKE_RUN_LEVELS]]
    except ValueError as exc:
        ap.error(f"--gsd-levels: {exc}")
    field = resolve_field(args.init_field)
    segmenter = Segmenter(weights_for_bands(field.bands))
    for levels in level_sets:
        text = ",".join(f"{g:g}" for g in levels.gsd_cm)
        for renderer in args.renderers.split(","):
            data, _ = initialisation_data(field, levels, segmenter, renderer=renderer)
            with World(field, renderer=renderer) as world:
                _, key = init_key(field, segmenter, levels, world)
            target = args.out / shipped_name(field, key)
            with atomic_path(target) as tmp:
                tmp.write_text(data.to_json())
            print(f"wrote {target} ({renderer}, levels {text} cm/px, {len(data.regions)} regions)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
