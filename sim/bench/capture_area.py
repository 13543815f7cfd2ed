"""Capture cost by field area (`python -m sim farm-bench --capture-by-area`): the same stretch of a
3 cm/px lawnmower flown camera-only over farm fields of 0.24 to 9 ha, each in a fresh process.

Per area: milliseconds per World.capture (median and mean, the render, its texture and the
labels), texture loads and render-client reopens of the streamed ground, and the process's peak
resident memory.  The tiles the stretch touches are painted first, in another process, and not
timed (a mission flies a cached field).  With full=True every pose of the field's lawnmower is captured (the peak
memory of a whole-field survey's rendering and labels; segmentation and the map are not part
of it).  ground="tiles" measures the whole-field textures of sim.world.ground instead (fields up
to 4 ha, as plain Fields with whole memory-mapped arrays).
"""
from __future__ import annotations

import multiprocessing
import resource
import time

import numpy as np

AREAS = ("synthetic:5:60x40:farm", "synthetic:5:100x100:farm", "synthetic:5:200x200:farm", "synthetic:5:300x300:farm")
STRETCH = 40  # captures per area: a stretch of the lawnmower through the field's middle


def _touched_tiles(field, camera, poses) -> set[tuple[int, int]]:
    from sim.core.camera import ground_footprint_polygon
    from sim.core.geometry import Rect

    t, out = field.tiles.tile_px, set()
    for pose in poses:
        fp = ground_footprint_polygon(camera, pose)
        box = Rect.around(fp, 1.0)
        c0, c1 = max(0, int(box.x0 / field.gsd_m) // t), min(field.tile_grid[1] - 1, int(box.x1 / field.gsd_m) // t)
        r0 = max(0, int((field.height_m - box.y1) / field.gsd_m) // t)
        r1 = min(field.tile_grid[0] - 1, int((field.height_m - box.y0) / field.gsd_m) // t)
        out.update((i, j) for i in range(r0, r1 + 1) for j in range(c0, c1 + 1))
    return out


def _plan(spec: str, gsd_cm: float, n: int, full: bool, cache_dir: str | None):
    """(field, camera, the poses captured): the whole lawnmower, or n consecutive poses from its middle."""
    from planner.coverage import coverage_plan
    from sim.core.camera import CameraModel
    from sim.world.field_io import resolve_farm_field

    camera = CameraModel()
    field = resolve_farm_field(spec, cache_dir=cache_dir)
    plan = coverage_plan(camera, field.data_mask, camera.altitude_for_gsd(gsd_cm / 100.0))
    if full or len(plan) <= n:
        return field, camera, plan, len(plan)
    mid = len(plan) // 2 - n // 2  # a stretch of the same length on every field
    return field, camera, plan[mid: mid + n], len(plan)


def _paint(spec: str, gsd_cm: float, n: int, full: bool, cache_dir: str | None) -> float:
    """Paint the tiles the captures will touch (every tile with full=True, in 2 processes); seconds."""
    field, camera, poses, _ = _plan(spec, gsd_cm, n, full, cache_dir)
    t0 = time.perf_counter()
    if full:
        field.generate(workers=2)
    else:
        for i, j in sorted(_touched_tiles(field, camera, poses)):
            field.tiles.tile(i, j)
    return time.perf_counter() - t0


def _one_area(spec: str, renderer: str, gsd_cm: float, n: int, full: bool, ground: str, cache_dir: str | None) -> dict:
    from sim.world.world import World

    field, camera, poses, plan_images = _plan(spec, gsd_cm, n, full, cache_dir)
    world_field = field if ground != "tiles" else field.to_field()
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    t0 = time.perf_counter()
    with World(world_field, renderer, cache_dir, ground=ground) as world:
        world_s = time.perf_counter() - t0
        ms = []
        for pose in poses:
            t0 = time.perf_counter()
            world.capture(camera, pose)
            ms.append(1000.0 * (time.perf_counter() - t0))
        g = world.ground
        loads = getattr(g, "loads", None)
        reopens = getattr(g, "reopens", None)
        rid = world.render_id
    ha = field.width_m * field.height_m / 1e4
    return {"field": spec, "ha": round(ha, 3), "plan_images": plan_images, "captures": len(ms),
            "world_s": round(world_s, 2), "capture_ms_median": float(np.median(ms)), "capture_ms_mean": float(np.mean(ms)),
            "capture_ms_first": ms[0], "texture_loads": loads, "reopens": reopens, "render_id": rid,
            "peak_rss_mb_before_world": rss_before, "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


def capture_by_area(specs=AREAS, renderer: str = "tiny", gsd_cm: float = 3.0, n: int = STRETCH, full: bool = False,
                    ground: str = "auto", cache_dir: str | None = None, report=print) -> dict:
    """One row per field spec (see the module notes), each measured in a fresh spawned process,
    and the ratio of each median capture time to the smallest field's."""
    from sim.core.machine import cpu_description

    ctx = multiprocessing.get_context("spawn")
    rows = []
    for spec in specs:
        if full:  # every tile, in 2 painting processes of this one (a pool's process may not start them)
            paint_s = _paint(spec, gsd_cm, n, full, cache_dir)
        else:
            with ctx.Pool(1) as pool:
                paint_s = pool.apply(_paint, (spec, gsd_cm, n, full, cache_dir))
        with ctx.Pool(1) as pool:
            row = pool.apply(_one_area, (spec, renderer, gsd_cm, n, full, ground, cache_dir))
        row["paint_s"] = round(paint_s, 2)
        rows.append(row)
        report(f"{row['field']} ({row['ha']:.2f} ha): {row['captures']} captures, {row['capture_ms_median']:.1f} ms median "
               f"({row['capture_ms_mean']:.1f} mean), {row['texture_loads']} texture loads, {row['reopens']} reopens, peak RSS "
               f"{row['peak_rss_mb']:.0f} MB; tiles painted first in {row['paint_s']:.1f} s")
    base = rows[0]["capture_ms_median"]
    for row in rows:
        row["ratio_to_smallest"] = row["capture_ms_median"] / base
    return {"rows": rows, "renderer": renderer, "gsd_cm": gsd_cm, "ground": ground, "full": full,
            "cpu": cpu_description(), "max_ratio": max(r["ratio_to_smallest"] for r in rows)}
