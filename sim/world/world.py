"""The simulated world: a headless PyBullet client holding the field ground, and the nadir camera
capture (RGB rendered at the camera's true pose + ground-truth labels).

Two grounds: "tiles" (sim.world.ground: the whole field as textured tiles in this client) and
"stream" (sim.world.stream_ground: each capture rendered from a window around its footprint, in
a render client of its own; this client keeps a collision box and a coarse overview texture for
the chase view of the mission video).  Labels are warped from the field's window around the
footprint in both (sim.core.window), so neither reads whole-field arrays per capture.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet as p

from sim.core.camera import CameraModel, ground_footprint_polygon
from sim.core.capture import Capture
from sim.core.field import Field
from sim.core.geometry import Rect
from sim.core.pose import Pose
from sim.world.ground import MAX_TILE_PX, Ground
from sim.world.render import image_to_field_matrix, load_renderer, render_rgb, warp_labels
from sim.world.stream_ground import TEXTURE_BUDGET_MB, StreamedGround, add_overview_ground

GROUNDS = ("auto", "tiles", "stream")
STREAM_ABOVE_PX = 100_000_000  # ground="auto" streams fields larger than this (the default field is 96 Mpx)
LABEL_MARGIN_PX = 2  # field pixels of margin around a footprint's label window


def stream_by_default(field) -> bool:
    """Whether ground="auto" streams this field: a field without whole arrays, or a large one."""
    return not isinstance(field, Field) or field.width_px * field.height_px > STREAM_ABOVE_PX


def footprint_label_rect(footprint_xy: np.ndarray, field_gsd_m: float) -> Rect:
    """The world rectangle whose labels a capture over `footprint_xy` samples (bounding box plus a margin)."""
    return Rect.around(footprint_xy, LABEL_MARGIN_PX * field_gsd_m)


class World:
    """A DIRECT PyBullet client with the field as ground; the flight stage loads the vehicle into `client`.

    renderer: "auto" (EGL if it loads, else TinyRenderer with a warning), "egl" or "tiny".
    lod: bind per-capture LOD textures (None = on for both renderers; see sim.world.ground).
    match_egl: with TinyRenderer and LOD on, bind the nearest-sampling textures that reproduce
      EGL's bilinear/trilinear filtering (None = on; False binds the plain LOD levels, the
      behaviour before, kept for measuring; see sim.world.ground and sim.bench.parity).
    ground: "tiles", "stream" or "auto" (stream fields above STREAM_ABOVE_PX and tiled farm
      fields, which have no whole arrays; see the module notes).  `render_client` is the client
      the camera renders in (this one for "tiles").
    texture_budget_mb: the streamed ground's texture memory per render client.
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
        ground: str = "auto",
        texture_budget_mb: float = TEXTURE_BUDGET_MB,
    ) -> None:
        if not (isinstance(field, Field) or callable(getattr(field, "window", None))):
            raise ValueError(f"World needs a sim.core.field.Field (or a tiled field with .window), got {type(field).__name__}")
        if ground not in GROUNDS:
            raise ValueError(f"World ground must be one of {GROUNDS}, got {ground!r}")
        stream = ground == "stream" or (ground == "auto" and stream_by_default(field))
        if not stream and not isinstance(field, Field):
            raise ValueError(f"World ground='tiles' needs a Field with whole arrays; {field.name} is tiled: use ground='stream'")
        self.field = field
        self.client: int = p.connect(p.DIRECT)
        if self.client < 0:
            raise RuntimeError("could not open a PyBullet DIRECT connection")
        self._plugin: int | None = None
        self.ground: Ground | StreamedGround | None = None
        try:
            lod_on = True if lod is None else bool(lod)
            if stream:
                self.ground = StreamedGround(field, renderer, cache_dir, lod=lod_on, budget_mb=texture_budget_mb,
                                             max_tile_px=max_tile_px)
                self.ground.nearest_sampling = (lod_on and self.ground.renderer == "tiny"
                                                and (True if match_egl is None else bool(match_egl)))
                self.renderer = self.ground.renderer
                add_overview_ground(self.client, field, cache_dir)
            else:
                self.renderer, self._plugin = load_renderer(self.client, renderer)
                self.ground = Ground(
                    self.client, field, cache_dir, max_tile_px=max_tile_px, lod=lod_on,
                    nearest_sampling=lod_on and self.renderer == "tiny" and (True if match_egl is None else bool(match_egl)),
                )
        except BaseException:
            self.close()
            raise

    @property
    def streamed(self) -> bool:
        return isinstance(self.ground, StreamedGround)

    @property
    def render_client(self) -> int:
        """The client the camera renders in (the streamed ground's own, or this one)."""
        return self.ground.client if self.streamed else self.client

    @property
    def render_id(self) -> str:
        """What the images depend on besides field, camera and pose: the renderer and its texture
        method.  Caches of rendered results (the offline initialisation's) key on this rather than
        on `renderer`, so a change of texture method never reads an old entry as valid."""
        rid = self.renderer if self.ground.lod else f"{self.renderer}:full-resolution"
        rid = f"{rid}:egl-filter-1" if self.ground.nearest_sampling else rid
        return f"{rid}:stream-1" if self.streamed else rid

    @property
    def connected(self) -> bool:
        return self.client >= 0

    def capture(self, camera: CameraModel, pose: Pose, time_s: float = 0.0) -> Capture:
        """One nadir shot from `pose` (optical centre, yaw): rendered RGB + warped labels."""
        if not self.connected:
            raise RuntimeError("World is closed")
        gsd = camera.gsd(pose.z)
        footprint = ground_footprint_polygon(camera, pose)
        self.ground.bind_for_view(gsd, footprint)
        rgb = render_rgb(self.render_client, self.renderer, camera, pose)
        h2f = image_to_field_matrix(self.field, camera, pose)
        win = self.field.window(footprint_label_rect(footprint, self.field.gsd_m), self.field.gsd_m)
        labels = warp_labels(win.labels, win.field_to_window_matrix() @ h2f, camera.image_width_px, camera.image_height_px)
        return Capture(rgb=rgb, labels=labels, pose=pose, gsd_m=gsd, image_to_field=h2f, time_s=float(time_s),
                       bands=self.field.bands)

    def close(self) -> None:
        """Unload the renderer plugin and disconnect (idempotent)."""
        if self.client < 0:
            return
        try:
            if isinstance(self.ground, StreamedGround):
                self.ground.close()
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
