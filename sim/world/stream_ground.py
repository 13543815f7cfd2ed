"""The ground streamed from the field's windows: one textured quad under each capture's footprint.

Why: sim.world.ground binds textures of the whole field (tiles of 4096 px, each level and filter
variant loaded once and kept), so texture memory and load time grow with the field's area; a
9 ha farm field at 1 cm/px is 900 Mpx.  Here, before each capture, the ground is a single quad
covering the footprint's bounding box plus a margin, textured from `field.window(rect, texel)`
(sim.core.window) at the LOD level and filter variant sim.world.ground would bind (the same
rules: lod_level, nearest_variant, make_nearest_texture).  The texture's size depends on the
camera (its pixels and the level's texel), not on the field.

Windows are snapped to blocks of CHUNK_TEXELS texels of their level, so that they start on the
block grid of the next level too (its texels are whole blocks of the field's, as the tiles'
levels are: a streamed level image equals the tile's there), and a capture close to the last one
reuses its texture.  The margin (MARGIN_TEXELS) keeps the window's own edge, where EGL's bilinear
filter wraps around and the upsampled textures repeat the edge, outside every image.

Why a render client of its own: PyBullet frees no texture before its client disconnects (measured
for TinyRenderer and EGL: loadTexture adds its size or more to the process each time, and
resetSimulation frees nothing), so textures are loaded into a DIRECT client that holds only the
ground quads, and that client is closed and opened again once the textures it holds exceed
TEXTURE_BUDGET_MB (TinyRenderer reopens in milliseconds, the EGL plugin in about 0.5 s).
"""
from __future__ import annotations

import itertools
import math
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pybullet as p

from sim.core.geometry import Rect
from sim.core.io import cache_dir as core_cache_dir
from sim.core.window import pixels_rect, snap_window
from sim.world.ground import (
    COLLISION_THICKNESS_M,
    MAX_TILE_PX,
    TextureVariant,
    lod_level,
    make_nearest_texture,
    max_level,
    nearest_variant,
    write_quad_mesh,
)
from sim.world.render import load_renderer
from sim.world.tiles import THUMB_FACTOR

CHUNK_TEXELS = 8  # windows start and end on blocks of this many texels of their level (even: see the notes)
MARGIN_TEXELS = 4  # texels of margin around the footprint's bounding box (EGL blends 2 of the next level)
TEXTURE_BUDGET_MB = 64.0  # raw texture bytes a render client may hold before it is reopened
_HIDDEN_Z = -1.0e6  # where unused quads wait (beyond every far plane)


def load_texture(client: int, rgb: np.ndarray, path: Path) -> int:
    """Load an RGB image into `client` as a texture through a BMP file at `path` (deleted after)."""
    if not cv2.imwrite(str(path), cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write the ground texture {path}")
    try:
        tex = p.loadTexture(str(path), physicsClientId=client)
    finally:
        path.unlink(missing_ok=True)
    if tex < 0:
        raise RuntimeError(f"PyBullet could not load the ground texture {path}")
    return tex


@dataclass(frozen=True)
class WindowKey:
    """What a streamed texture shows: field pixels [r0, r1) x [c0, c1) as `variant`."""

    variant: TextureVariant
    r0: int
    r1: int
    c0: int
    c1: int


def footprint_window(footprint_xy: np.ndarray, level: int, field_gsd_m: float, field_height_px: int) -> tuple[int, int, int, int]:
    """(r0, r1, c0, c1) field pixels of the window for a footprint at `level`: its bounding box
    plus MARGIN_TEXELS, snapped outwards to blocks of CHUNK_TEXELS level texels."""
    fp = np.asarray(footprint_xy, dtype=float)
    if fp.ndim != 2 or fp.shape[1] != 2 or not np.isfinite(fp).all():
        raise ValueError(f"footprint must be N x 2 finite world points, got shape {fp.shape}")
    margin_m = MARGIN_TEXELS * field_gsd_m * 2**level
    return snap_window(Rect.around(fp, margin_m), field_height_px, field_gsd_m, CHUNK_TEXELS * 2**level)


def window_rect(key: WindowKey, field_gsd_m: float, field_height_px: int) -> Rect:
    """The world rectangle of a window's field pixels."""
    return pixels_rect(key.r0, key.r1, key.c0, key.c1, field_height_px, field_gsd_m)


def window_texture(field, key: WindowKey) -> np.ndarray:
    """The texture of a window: its level image (field.window at the level's texel), upsampled and
    blended with the next level as the variant says (sim.world.ground.make_nearest_texture)."""
    rect = window_rect(key, field.gsd_m, field.height_px)
    v = key.variant
    level_img = field.window(rect, field.gsd_m * 2**v.level).rgb
    if v.plain:
        return level_img
    nxt = field.window(rect, field.gsd_m * 2 ** (v.level + 1)).rgb if v.blend_q else None
    return make_nearest_texture(level_img, nxt, v)


class StreamedGround:
    """The field's ground in a render client of its own, streamed per capture (see the module notes).

    renderer: "auto", "egl" or "tiny", loaded into the render client (`renderer` holds the one loaded).
    lod: bind the LOD level of each capture's GSD (False: always the field's own texels).
    nearest_sampling: bind the textures that make a nearest-sampling renderer reproduce EGL's filter.
    """

    def __init__(self, field, renderer: str = "auto", cache_dir: Path | None = None, *, lod: bool = True,
                 nearest_sampling: bool | None = None, budget_mb: float = TEXTURE_BUDGET_MB,
                 max_tile_px: int = MAX_TILE_PX) -> None:
        if not (budget_mb > 0):
            raise ValueError(f"StreamedGround budget_mb must be > 0, got {budget_mb!r}")
        self.field = field
        self.lod = bool(lod)
        self.budget_bytes = float(budget_mb) * 1e6
        # the coarsest level: as a full tile of sim.world.ground has it (the field's own extent when smaller)
        self.top_level = max_level(min(field.width_px, max_tile_px), min(field.height_px, max_tile_px))
        self._mesh_dir = core_cache_dir(cache_dir) / "ground-stream"
        self._mesh_dir.mkdir(parents=True, exist_ok=True)
        self._tmp = Path(tempfile.mkdtemp(prefix="textures-", dir=self._mesh_dir))
        self._names = itertools.count()
        self.client = -1
        self._plugin: int | None = None
        self.renderer = renderer
        self.loads = 0  # textures built and loaded so far
        self.reopens = 0  # render clients closed for their texture memory
        self._open(renderer)
        self.nearest_sampling = (self.renderer == "tiny") if nearest_sampling is None else bool(nearest_sampling)

    # -- the render client

    def _open(self, renderer: str) -> None:
        client = p.connect(p.DIRECT)
        if client < 0:
            raise RuntimeError("could not open a PyBullet DIRECT connection for the ground")
        self.client = client
        try:
            self.renderer, self._plugin = load_renderer(client, renderer)
        except BaseException:
            p.disconnect(client)
            self.client = -1
            raise
        self._bodies: dict[tuple[int, int, float], int] = {}
        self._textures: dict[WindowKey, int] = {}
        self._held_bytes = 0
        self._shown: int | None = None
        self.bound: WindowKey | None = None

    def _close_client(self) -> None:
        if self.client < 0:
            return
        try:
            if self._plugin is not None:
                p.unloadPlugin(self._plugin, physicsClientId=self.client)
        finally:
            p.disconnect(self.client)
            self.client, self._plugin = -1, None

    def close(self) -> None:
        """Close the render client and delete the temporary texture folder (idempotent)."""
        try:
            self._close_client()
        finally:
            shutil.rmtree(self._tmp, ignore_errors=True)

    @property
    def held_mb(self) -> float:
        """Raw bytes of the textures the render client holds now, MB."""
        return self._held_bytes / 1e6

    # -- binding

    def variant_for(self, camera_gsd_m: float) -> TextureVariant:
        if not self.lod:
            return TextureVariant(0)
        if self.nearest_sampling:
            return nearest_variant(camera_gsd_m, self.field.gsd_m, self.top_level, {k.variant for k in self._textures})
        return TextureVariant(lod_level(camera_gsd_m, self.field.gsd_m, self.top_level))

    def key_for(self, camera_gsd_m: float, footprint_xy: np.ndarray) -> WindowKey:
        """The window a capture of camera_gsd_m over `footprint_xy` (world corners) binds."""
        v = self.variant_for(camera_gsd_m)
        r0, r1, c0, c1 = footprint_window(footprint_xy, v.level, self.field.gsd_m, self.field.height_px)
        return WindowKey(v, r0, r1, c0, c1)

    def bind_for_view(self, camera_gsd_m: float, footprint_xy: np.ndarray) -> int:
        """Show the window of this view (building and loading its texture unless held); returns the
        number of textures loaded (0 or 1)."""
        key = self.key_for(camera_gsd_m, footprint_xy)
        if key == self.bound:
            return 0
        tex = self._textures.get(key)
        loaded = 0
        if tex is None:
            rgb = window_texture(self.field, key)
            if self._held_bytes + rgb.nbytes > self.budget_bytes and self._textures:
                self._close_client()
                self._open(self.renderer)
                self.reopens += 1
            tex = self._load(rgb)
            self._textures[key] = tex
            self._held_bytes += rgb.nbytes
            self.loads += 1
            loaded = 1
        body = self._body(key)
        if self._shown is not None and self._shown != body:
            p.resetBasePositionAndOrientation(self._shown, [0.0, 0.0, _HIDDEN_Z], [0, 0, 0, 1], physicsClientId=self.client)
        rect = window_rect(key, self.field.gsd_m, self.field.height_px)
        p.resetBasePositionAndOrientation(body, [rect.x0, rect.y0, 0.0], [0, 0, 0, 1], physicsClientId=self.client)
        p.changeVisualShape(body, -1, textureUniqueId=tex, physicsClientId=self.client)
        self._shown, self.bound = body, key
        return loaded

    def _load(self, rgb: np.ndarray) -> int:
        # a new name each time: TinyRenderer answers a path it has loaded with the old texture
        return load_texture(self.client, rgb, self._tmp / f"w{os.getpid()}_{next(self._names)}.bmp")

    def _body(self, key: WindowKey) -> int:
        """The quad of this window's size (one per size: a mesh file each, see sim.world.ground)."""
        g = self.field.gsd_m
        size = (key.c1 - key.c0, key.r1 - key.r0, g)
        body = self._bodies.get(size)
        if body is None:
            path = write_quad_mesh(self._mesh_dir / f"quad_{size[0]}x{size[1]}_g{g!r}.obj", size[0] * g, size[1] * g)
            vis = p.createVisualShape(p.GEOM_MESH, fileName=str(path), rgbaColor=[1, 1, 1, 1], physicsClientId=self.client)
            if vis < 0:
                raise RuntimeError(f"PyBullet could not create the ground quad {path}")
            body = p.createMultiBody(0.0, -1, vis, [0.0, 0.0, _HIDDEN_Z], physicsClientId=self.client)
            self._bodies[size] = body
        return body


def texel_count(camera_px: tuple[int, int], camera_gsd_m: float, field_gsd_m: float, top_level: int, upsample: int = 1) -> int:
    """An upper bound on a streamed texture's texels for a camera of camera_px at camera_gsd_m,
    any yaw: the footprint's diagonal in level texels, plus margin and snapping, squared."""
    level = lod_level(camera_gsd_m, field_gsd_m, top_level)
    diag = math.hypot(*camera_px) * camera_gsd_m / (field_gsd_m * 2**level)
    side = CHUNK_TEXELS * (math.ceil((diag + 2 * MARGIN_TEXELS) / CHUNK_TEXELS) + 1)
    return (side * upsample) ** 2


OVERVIEW_PX = 2048  # longest side of the overview texture of the flight client's ground


def overview_image(field, max_px: int = OVERVIEW_PX) -> np.ndarray:
    """A coarse image of the whole field, longest side at most max_px, without reading it whole:
    a farm field's overview from its layout or thumbnails, else every k-th pixel of the arrays
    (the chase view of the mission video shows it; captures never do)."""
    k = max(1, math.ceil(max(field.width_px, field.height_px) / max_px))
    overview = getattr(field, "overview", None)
    if callable(overview):  # a farm field: its tiles' thumbnails once painted (16 px blocks), else its layout
        rgb = overview(field.gsd_m * (THUMB_FACTOR * math.ceil(k / THUMB_FACTOR) if field.is_generated else k))[0]
    else:
        rgb = np.asarray(field.rgb[k // 2::k, k // 2::k])
    h, w = rgb.shape[:2]
    w4 = 4 * max(1, math.ceil(w / 4))  # EGL row alignment (see sim.world.ground.level_shape)
    return np.ascontiguousarray(rgb if w4 == w else cv2.resize(rgb, (w4, h), interpolation=cv2.INTER_AREA))


def add_overview_ground(client: int, field, cache_dir: Path | None = None) -> int:
    """One static body for the whole field in `client`: a thin collision box with its top at z = 0
    and a quad textured with overview_image; returns its id."""
    w_m, h_m = field.width_m, field.height_m
    folder = core_cache_dir(cache_dir) / "ground-stream"
    folder.mkdir(parents=True, exist_ok=True)
    mesh = write_quad_mesh(folder / f"overview_{w_m!r}x{h_m!r}.obj", w_m, h_m)
    half_t = 0.5 * COLLISION_THICKNESS_M
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.5 * w_m, 0.5 * h_m, half_t],
                                 collisionFramePosition=[0.5 * w_m, 0.5 * h_m, -half_t], physicsClientId=client)
    vis = p.createVisualShape(p.GEOM_MESH, fileName=str(mesh), rgbaColor=[1, 1, 1, 1], physicsClientId=client)
    if col < 0 or vis < 0:
        raise RuntimeError(f"PyBullet could not create the overview ground of {field.name}")
    body = p.createMultiBody(0.0, col, vis, [0.0, 0.0, 0.0], physicsClientId=client)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        tex = load_texture(client, overview_image(field), Path(tmp) / "overview.bmp")
    p.changeVisualShape(body, -1, textureUniqueId=tex, physicsClientId=client)
    return body
