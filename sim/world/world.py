"""The simulated world: a headless PyBullet client holding the textured field ground, and the
nadir camera capture (RGB rendered at the camera's true pose + ground-truth labels)."""
from __future__ import annotations

import statistics
import time
import warnings
from pathlib import Path

import numpy as np
import pybullet as p

from sim.core.camera import CameraModel, ground_footprint_polygon
from sim.core.pose import Pose
from sim.core.capture import Capture
from sim.core.field import Field
from sim.world.ground import MAX_TILE_PX, Ground
from sim.world.render import image_to_field_matrix, load_renderer, render_rgb, warp_labels


class World:
    """A DIRECT PyBullet client with the field as ground; the flight stage loads the vehicle into `client`.

    renderer: "auto" (EGL if it loads, else TinyRenderer with a warning), "egl" or "tiny".
    lod: bind per-capture LOD textures (None = on for both renderers; see sim.world.ground).
    """

    def __init__(
        self,
        field: Field,
        renderer: str = "auto",
        cache_dir: Path | None = None,
        *,
        lod: bool | None = None,
        max_tile_px: int = MAX_TILE_PX,
    ) -> None:
        if not isinstance(field, Field):
            raise ValueError(f"World needs a sim.core.field.Field, got {type(field).__name__}")
        self.field = field
        self.client: int = p.connect(p.DIRECT)
        if self.client < 0:
            raise RuntimeError("could not open a PyBullet DIRECT connection")
        self._plugin: int | None = None
        try:
            self.renderer, self._plugin = load_renderer(self.client, renderer)
            self.ground = Ground(
                self.client, field, cache_dir, max_tile_px=max_tile_px, lod=True if lod is None else bool(lod)
            )
        except BaseException:
            self.close()
            raise

    @property
    def connected(self) -> bool:
        return self.client >= 0

    def capture(self, camera: CameraModel, pose: Pose, time_s: float = 0.0) -> Capture:
        """One nadir shot from `pose` (optical centre, yaw): rendered RGB + warped labels."""
        if not self.connected:
            raise RuntimeError("World is closed")
        gsd = camera.gsd(pose.z)
        self.ground.bind_for_view(gsd, ground_footprint_polygon(camera, pose))
        rgb = render_rgb(self.client, self.renderer, camera, pose)
        h2f = image_to_field_matrix(self.field, camera, pose)
        labels = warp_labels(self.field.labels, h2f, camera.image_width_px, camera.image_height_px)
        return Capture(rgb=rgb, labels=labels, pose=pose, gsd_m=gsd, image_to_field=h2f, time_s=float(time_s))

    def close(self) -> None:
        """Unload the renderer plugin and disconnect (idempotent)."""
        if self.client < 0:
            return
        try:
            if self._plugin is not None:
                p.unloadPlugin(self._plugin, physicsClientId=self.client)
        finally:
            try:
                p.disconnect(self.client)
            finally:
                self.client = -1
                self._plugin = None

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass


def synthetic_field(width_px: int = 6000, height_px: int = 4000, gsd_m: float = 0.004, seed: int = 0) -> Field:
    """A deterministic field with crop rows, weeds and per-pixel soil noise (high frequencies on purpose)."""
    rng = np.random.default_rng(seed)
    rows = np.arange(height_px)[:, None]
    cols = np.arange(width_px)[None, :]
    period = max(4, int(round(0.75 / gsd_m)))
    crop = (np.abs((cols % period) - period // 2) < period // 6) & ((rows // max(1, period // 3)) % 2 == 0)
    weed = rng.random((height_px // 16 + 1, width_px // 16 + 1)) < 0.02
    weed = np.kron(weed, np.ones((16, 16), dtype=bool))[:height_px, :width_px] & ~crop
    labels = np.zeros((height_px, width_px), np.uint8)
    labels[crop] = 1
    labels[weed] = 2
    del crop, weed
    palette = np.array([[110, 85, 60], [40, 150, 40], [170, 200, 30]], np.int16)
    rgb = np.empty((height_px, width_px, 3), np.uint8)
    for r0 in range(0, height_px, 512):  # in row chunks: no full-size int16 temporaries
        sl = slice(r0, min(r0 + 512, height_px))
        noise = rng.integers(-40, 41, (sl.stop - sl.start, width_px, 1), dtype=np.int16)
        rgb[sl] = np.clip(palette[labels[sl]] + noise, 0, 255)
    return Field("synthetic", rgb, labels, gsd_m, source="sim.world.synthetic_field")


def _median_capture_ms(world: World, camera: CameraModel, gsd_m: float, repeats: int) -> tuple[float, float]:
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


def benchmark_render(field: Field | None = None, repeats: int = 30, cache_dir: Path | None = None) -> dict:
    """Median ms of a 480 x 360 capture (RGB + labels) at GSD 1 and 3 cm/px for each renderer.

    Keys: render_ms_egl, render_ms_tiny (wall, worst of the two GSDs; NaN where EGL cannot load),
    render_ms_<renderer>_gsd1 / _gsd3 (wall), cpu_ms_<renderer>_gsd1 / _gsd3 (process CPU time,
    all threads), load_s_<renderer> (World construction incl. ground).
    """
    field = field if field is not None else synthetic_field()
    camera = CameraModel()
    out: dict = {"field": field.name, "field_px": [field.width_px, field.height_px]}
    for renderer in ("egl", "tiny"):
        t0 = time.perf_counter()
        try:
            world = World(field, renderer, cache_dir)
        except RuntimeError as exc:
            warnings.warn(f"benchmark_render: skipping {renderer}: {exc}", RuntimeWarning)
            out[f"render_ms_{renderer}"] = float("nan")
            continue
        with world:
            out[f"load_s_{renderer}"] = time.perf_counter() - t0
            per_gsd = []
            for g in (1, 3):
                ms, cpu_ms = _median_capture_ms(world, camera, g / 100.0, repeats)
                out[f"render_ms_{renderer}_gsd{g}"] = ms
                out[f"cpu_ms_{renderer}_gsd{g}"] = cpu_ms
                per_gsd.append(ms)
            out[f"render_ms_{renderer}"] = max(per_gsd)
    return out
