"""The simulated world: a headless PyBullet client holding the textured field ground, and the
nadir camera capture (RGB rendered at the camera's true pose + ground-truth labels)."""
from __future__ import annotations

from pathlib import Path

import pybullet as p

from sim.core.camera import CameraModel, ground_footprint_polygon
from sim.core.capture import Capture
from sim.core.field import Field
from sim.core.pose import Pose
from sim.world.ground import MAX_TILE_PX, Ground
from sim.world.render import image_to_field_matrix, load_renderer, render_rgb, warp_labels


class World:
    """A DIRECT PyBullet client with the field as ground; the flight stage loads the vehicle into `client`.

    renderer: "auto" (EGL if it loads, else TinyRenderer with a warning), "egl" or "tiny".
    lod: bind per-capture LOD textures (None = on for both renderers; see sim.world.ground).
    match_egl: with TinyRenderer and LOD on, bind the nearest-sampling textures that reproduce
      EGL's bilinear/trilinear filtering (None = on; False binds the plain LOD levels, the
      behaviour before, kept for measuring; see sim.world.ground and sim.bench.parity).
    """

    def __init__(
        self,
        field: Field,
        renderer: str = "auto",
        cache_dir: Path | None = None,
        *,
        lod: bool | None = None,
        max_tile_px: int = MAX_TILE_PX,
        match_egl: bool | None = None,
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
            lod_on = True if lod is None else bool(lod)
            self.ground = Ground(
                self.client, field, cache_dir, max_tile_px=max_tile_px, lod=lod_on,
                nearest_sampling=lod_on and self.renderer == "tiny" and (True if match_egl is None else bool(match_egl)),
            )
        except BaseException:
            self.close()
            raise

    @property
    def render_id(self) -> str:
        """What the images depend on besides field, camera and pose: the renderer and its texture
        method.  Caches of rendered results (the offline initialisation's) key on this rather than
        on `renderer`, so a change of texture method never reads an old entry as valid."""
        rid = self.renderer if self.ground.lod else f"{self.renderer}:full-resolution"
        return f"{rid}:egl-filter-1" if self.ground.nearest_sampling else rid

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
        return Capture(rgb=rgb, labels=labels, pose=pose, gsd_m=gsd, image_to_field=h2f, time_s=float(time_s),
                       bands=self.field.bands)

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
