"""One capture (render + label warp) at GSD 1 and 3 cm/px, for each renderer."""
from __future__ import annotations

import statistics
import time
import warnings
from pathlib import Path

import numpy as np

from sim.core.camera import CameraModel
from sim.core.field import Field
from sim.core.pose import Pose
from sim.world.world import World


def median_capture_ms(world: World, camera: CameraModel, gsd_m: float, repeats: int) -> tuple[float, float]:
    """Median (wall, process CPU) ms of World.capture over a grid of poses at one GSD.

    The first pass over the poses warms the LOD levels and is not timed.  CPU time is reported
    because the wall time on a shared machine mostly measures the other processes.
    """
    f = world.field
    z = camera.altitude_for_gsd(gsd_m)
    fw, fh = camera.footprint(z)
    xs = np.linspace(min(0.5 * fw, 0.5 * f.width_m), max(f.width_m - 0.5 * fw, 0.5 * f.width_m), 4)
    ys = np.linspace(min(0.5 * fh, 0.5 * f.height_m), max(f.height_m - 0.5 * fh, 0.5 * f.height_m), 3)
    poses = [Pose(float(x), float(y), z, yaw=0.1 * i) for i, (x, y) in enumerate((x, y) for y in ys for x in xs)]
    for pose in poses:  # warm-up: builds/loads the levels this GSD needs
        world.capture(camera, pose)
    wall, cpu = [], []
    for i in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        world.capture(camera, poses[i % len(poses)])
        wall.append(1000.0 * (time.perf_counter() - t0))
        cpu.append(1000.0 * (time.process_time() - c0))
    return statistics.median(wall), statistics.median(cpu)


def bench_render(field: Field, repeats: int = 30, cache_dir: Path | None = None) -> dict:
    """Median ms of a 480 x 360 capture (RGB + labels) at GSD 1 and 3 cm/px for each renderer.

    Keys: render_ms_egl, render_ms_tiny (wall, worst of the two GSDs; NaN where EGL cannot load),
    render_ms_<renderer>_gsd1 / _gsd3 (wall), cpu_ms_<renderer>_gsd1 / _gsd3 (process CPU time,
    all threads), load_s_<renderer> (World construction incl. ground).
    """
    camera = CameraModel()
    out: dict = {"field": field.name, "field_px": [field.width_px, field.height_px]}
    for renderer in ("egl", "tiny"):
        t0 = time.perf_counter()
        try:
            world = World(field, renderer, cache_dir)
        except RuntimeError as exc:
            warnings.warn(f"bench_render: skipping {renderer}: {exc}", RuntimeWarning)
            out[f"render_ms_{renderer}"] = float("nan")
            continue
        with world:
            out[f"load_s_{renderer}"] = time.perf_counter() - t0
            per_gsd = []
            for g in (1, 3):
                ms, cpu_ms = median_capture_ms(world, camera, g / 100.0, repeats)
                out[f"render_ms_{renderer}_gsd{g}"] = ms
                out[f"cpu_ms_{renderer}_gsd{g}"] = cpu_ms
                per_gsd.append(ms)
            out[f"render_ms_{renderer}"] = max(per_gsd)
    return out
