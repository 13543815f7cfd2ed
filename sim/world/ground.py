"""The textured ground: field tiles as PyBullet bodies and level-of-detail (LOD) textures.

Why tiles: one texture for a whole field would be far too large (EGL renders blank above about
16k px, and TinyRenderer copies the texture into every model), so the field is cut into tiles of
at most 4096 px, one static body each (thin box collision + textured quad visual on the same body,
top surface at z = 0).  Each tile has its own mesh file: the EGL plugin shares one graphics shape,
and so one texture, between all bodies made from the same file.

Why LOD: TinyRenderer samples textures nearest-neighbour without mipmaps, so a camera whose pixels
are larger than the field's texels aliases badly.  Before a capture the ground binds, for each
visible tile, the power-of-two texture level whose texel size is closest (in log scale) to the
camera's GSD.  Levels are area-averaged (cv2.INTER_AREA) from the full-resolution field, built
lazily and cached on disk as BMP (PyBullet's loadTexture needs files; BMP writes in ~20 ms and
loads ~3x faster than PNG), keyed by a hash of the field's RGB.  LOD is used for EGL too: EGL's
own mipmaps give about the same error against an area-averaged reference (measured 5.5 vs 5.8
grey levels at 3 cm/px over a 0.5 cm/px noise field), while LOD avoids loading full-resolution
textures (memory, load time) and is better at power-of-two ratios.

Texture orientation (measured for both renderers): UV (0, 0) is the texture image's bottom-left,
so with the tile's south-west corner at the bottom-left of its UV rectangle the image's top row
lands on the north edge, i.e. field row 0 at y = height_m.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pybullet as p

from sim.core.field import Field
from sim.core.io import atomic_path
from sim.core.io import cache_dir as core_cache_dir

MAX_TILE_PX = 4096
OVERVIEW_TEXTURE_PX = 512  # level bound before any capture: longest tile side at most this
COLLISION_THICKNESS_M = 0.1

_QUAD_OBJ = """# ground tile quad in metres (body frame: south-west corner at the origin); UVs select the
# unpadded tile inside its padded texture (UV (0, 0) is the texture's bottom-left)
v 0 0 0
v {w!r} 0 0
v {w!r} {h!r} 0
v 0 {h!r} 0
vt {u0!r} {v0!r}
vt {u1!r} {v0!r}
vt {u1!r} {v1!r}
vt {u0!r} {v1!r}
vn 0 0 1
f 1/1/1 2/2/1 3/3/1
f 1/1/1 3/3/1 4/4/1
"""


@dataclass(frozen=True)
class TileSpec:
    """One ground tile: index (row, col) in the tile grid and its field pixel bounds [r0, r1) x [c0, c1)."""

    row: int
    col: int
    r0: int
    r1: int
    c0: int
    c1: int

    @property
    def width_px(self) -> int:
        return self.c1 - self.c0

    @property
    def height_px(self) -> int:
        return self.r1 - self.r0

    def world_rect(self, field_height_px: int, gsd_m: float) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) in world metres; field row 0 is the north edge y = height_m."""
        return (
            self.c0 * gsd_m,
            (field_height_px - self.r1) * gsd_m,
            self.c1 * gsd_m,
            (field_height_px - self.r0) * gsd_m,
        )


def tile_grid(width_px: int, height_px: int, max_tile_px: int = MAX_TILE_PX) -> list[TileSpec]:
    """Cut a width x height raster into tiles of at most max_tile_px (full tiles first, remainder last).

    Full tiles keep a power-of-two size (for max_tile_px a power of two), so their LOD texels are
    exactly gsd * 2**level.
    """
    if width_px < 1 or height_px < 1:
        raise ValueError(f"tile_grid: raster size must be >= 1 px, got {width_px} x {height_px}")
    if max_tile_px < 1:
        raise ValueError(f"tile_grid: max_tile_px must be >= 1, got {max_tile_px}")
    rows = list(range(0, height_px, max_tile_px))
    cols = list(range(0, width_px, max_tile_px))
    return [
        TileSpec(i, j, r0, min(r0 + max_tile_px, height_px), c0, min(c0 + max_tile_px, width_px))
        for i, r0 in enumerate(rows)
        for j, c0 in enumerate(cols)
    ]


def max_level(width_px: int, height_px: int) -> int:
    """Coarsest useful level of a tile: the one whose longest side has shrunk to about one texel."""
    return max(0, int(math.floor(math.log2(max(width_px, height_px)))))


TEXTURE_ROW_ALIGN_PX = 64  # tile texture widths are a multiple of this (see level_shape)
TILE_PAD_PX = 64  # texels of neighbouring field around each tile texture (see TextureLayout)


@dataclass(frozen=True)
class TextureLayout:
    """Where a tile sits in its padded texture (full-resolution texels).

    Each tile texture carries TILE_PAD_PX of the neighbouring field on every side (edge-replicated
    outside the field) and is widened to a multiple of TEXTURE_ROW_ALIGN_PX.  Why: the EGL plugin
    filters bilinearly with wrap-around, so an unpadded tile would blend its edge texels with the
    opposite edge (visible seams); and widths must stay a multiple of 4 (see level_shape).  The
    quad's UVs select the tile inside the padding; every level is a resize of the whole padded
    image, so these fractions hold at every level.
    """

    width: int  # padded texture width
    height: int  # padded texture height
    left: int
    top: int
    tile_width: int
    tile_height: int

    def uv_rect(self) -> tuple[float, float, float, float]:
        """(u0, v0, u1, v1) of the tile's south-west and north-east corners (v up from the bottom row)."""
        bottom = self.height - self.top - self.tile_height
        return (
            self.left / self.width,
            bottom / self.height,
            (self.left + self.tile_width) / self.width,
            (bottom + self.tile_height) / self.height,
        )


def padded_width(width_px: int, align: int = TEXTURE_ROW_ALIGN_PX) -> int:
    """width_px rounded up to a multiple of `align`."""
    return int(math.ceil(width_px / align) * align)


def texture_layout(tile: "TileSpec", pad: int = TILE_PAD_PX) -> TextureLayout:
    """Padded texture layout of a tile (see TextureLayout)."""
    return TextureLayout(
        width=padded_width(tile.width_px + 2 * pad),
        height=tile.height_px + 2 * pad,
        left=pad,
        top=pad,
        tile_width=tile.width_px,
        tile_height=tile.height_px,
    )


def padded_tile_pixels(rgb: np.ndarray, tile: "TileSpec", layout: TextureLayout) -> np.ndarray:
    """Full-resolution padded texture of a tile: neighbouring field around it, edges replicated."""
    fh, fw = rgb.shape[:2]
    r0, c0 = tile.r0 - layout.top, tile.c0 - layout.left
    r1, c1 = r0 + layout.height, c0 + layout.width
    cr0, cc0, cr1, cc1 = max(r0, 0), max(c0, 0), min(r1, fh), min(c1, fw)
    crop = rgb[cr0:cr1, cc0:cc1]
    if (cr0, cc0, cr1, cc1) == (r0, c0, r1, c1):
        return np.ascontiguousarray(crop)
    return cv2.copyMakeBorder(crop, cr0 - r0, r1 - cr1, cc0 - c0, c1 - cc1, cv2.BORDER_REPLICATE)


def level_shape(texture_width_px: int, height_px: int, level: int) -> tuple[int, int]:
    """(width, height) in texels of a (padded) tile texture at `level` (level 0 = full resolution).

    Widths are kept a multiple of 4 texels: the EGL plugin uploads RGB rows with OpenGL's default
    4-byte row alignment and shears any texture whose row is not a multiple of 4 bytes (measured).
    With the tile padded to a multiple of 64 px (padded_width), levels 0-4 halve exactly; coarser
    levels round the width to a multiple of 4, which leaves texels slightly non-square but keeps
    the mapping exact (each level spans the same padded tile).
    """
    if level < 0:
        raise ValueError(f"LOD level must be >= 0, got {level}")
    s = 2**level
    if texture_width_px % (4 * s) == 0:
        w = texture_width_px // s
    else:
        w = max(4, 4 * int(round(texture_width_px / s / 4.0)))
    return w, max(1, int(round(height_px / s)))


def lod_level(camera_gsd_m: float, field_gsd_m: float, top_level: int) -> int:
    """Power-of-two level whose texel size field_gsd * 2**L is nearest to camera_gsd in log scale."""
    if not (camera_gsd_m > 0) or not (field_gsd_m > 0):
        raise ValueError(f"lod_level: GSDs must be > 0, got camera {camera_gsd_m!r}, field {field_gsd_m!r}")
    level = int(round(math.log2(camera_gsd_m / field_gsd_m)))
    return min(max(level, 0), top_level)


def overview_level(tile: TileSpec) -> int:
    """Level bound at load time (before any capture): longest side <= OVERVIEW_TEXTURE_PX."""
    longest = max(tile.width_px, tile.height_px)
    if longest <= OVERVIEW_TEXTURE_PX:
        return 0
    return int(math.ceil(math.log2(longest / OVERVIEW_TEXTURE_PX)))


def make_level_image(padded: np.ndarray, level: int) -> np.ndarray:
    """Area-averaged (cv2.INTER_AREA) copy of a padded full-resolution tile texture at `level`."""
    h, w = padded.shape[:2]
    lw, lh = level_shape(w, h, level)
    if (lw, lh) == (w, h):
        return np.ascontiguousarray(padded)
    return cv2.resize(padded, (lw, lh), interpolation=cv2.INTER_AREA)


def _write_atomic_bmp(path: Path, rgb: np.ndarray) -> None:
    """Write an RGB image as BMP atomically, so concurrent readers never see half a file."""
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
            raise OSError(f"could not write texture {tmp}")


class TextureCache:
    """Lazily built, disk-cached LOD textures of one field's tiles."""

    def __init__(self, field: Field, cache_dir: Path | None = None, max_tile_px: int = MAX_TILE_PX) -> None:
        self.field = field
        self.max_tile_px = int(max_tile_px)
        self.root = core_cache_dir(cache_dir) / "ground"
        self.dir = self.root / f"{field.digest}_{field.width_px}x{field.height_px}"
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OSError(f"cannot create the texture cache folder {self.dir}: {exc}") from exc

    def quad_obj(self, tile: TileSpec) -> Path:
        """The tile's own quad mesh file.

        One file per tile on purpose: the EGL plugin shares one graphics shape (and so one
        texture) between all bodies loaded from the same mesh file.
        """
        w_m, h_m = tile.width_px * self.field.gsd_m, tile.height_px * self.field.gsd_m
        u0, v0, u1, v1 = texture_layout(tile).uv_rect()
        text = _QUAD_OBJ.format(w=w_m, h=h_m, u0=u0, v0=v0, u1=u1, v1=v1)
        path = self.dir / f"t{self.max_tile_px}_r{tile.row}_c{tile.col}_g{self.field.gsd_m!r}.obj"
        if not path.exists() or path.read_text() != text:
            with atomic_path(path) as tmp:
                tmp.write_text(text)
        return path

    def path(self, tile: TileSpec, level: int) -> Path:
        """File of `tile` at `level`, built from the full-resolution field on first use."""
        path = self.dir / f"t{self.max_tile_px}p{TILE_PAD_PX}_r{tile.row}_c{tile.col}_L{level}.bmp"
        if not path.exists():
            padded = padded_tile_pixels(self.field.rgb, tile, texture_layout(tile))
            _write_atomic_bmp(path, make_level_image(padded, level))
        return path


@dataclass
class GroundTile:
    """A tile's body in the client, its loaded textures per level and the level bound now."""

    spec: TileSpec
    body_id: int
    rect: tuple[float, float, float, float]
    top_level: int
    textures: dict[int, int]
    bound_level: int = -1


class Ground:
    """The field as textured static bodies in a PyBullet client, with per-tile LOD binding."""

    def __init__(
        self,
        client: int,
        field: Field,
        cache_dir: Path | None = None,
        max_tile_px: int = MAX_TILE_PX,
        lod: bool = True,
    ) -> None:
        self.client = client
        self.field = field
        self.lod = lod
        self.cache = TextureCache(field, cache_dir, max_tile_px)
        self.binds = 0  # texture (re)binds so far; only level changes cost one
        self.tiles: list[GroundTile] = []
        for spec in tile_grid(field.width_px, field.height_px, max_tile_px):
            rect = spec.world_rect(field.height_px, field.gsd_m)
            w_m, h_m = rect[2] - rect[0], rect[3] - rect[1]
            half_t = 0.5 * COLLISION_THICKNESS_M
            col = p.createCollisionShape(
                p.GEOM_BOX,
                halfExtents=[0.5 * w_m, 0.5 * h_m, half_t],
                collisionFramePosition=[0.5 * w_m, 0.5 * h_m, -half_t],
                physicsClientId=client,
            )
            vis = p.createVisualShape(
                p.GEOM_MESH, fileName=str(self.cache.quad_obj(spec)), rgbaColor=[1, 1, 1, 1], physicsClientId=client
            )
            if col < 0 or vis < 0:
                raise RuntimeError(f"PyBullet could not create the ground shapes for tile {spec}")
            body = p.createMultiBody(0.0, col, vis, [rect[0], rect[1], 0.0], physicsClientId=client)
            tile = GroundTile(spec, body, rect, max_level(spec.width_px, spec.height_px), {})
            self.tiles.append(tile)
            self._bind(tile, overview_level(spec) if lod else 0)

    @property
    def body_ids(self) -> list[int]:
        return [t.body_id for t in self.tiles]

    def _bind(self, tile: GroundTile, level: int) -> None:
        if tile.bound_level == level:
            return
        tex = tile.textures.get(level)
        if tex is None:
            path = self.cache.path(tile.spec, level)
            tex = p.loadTexture(str(path), physicsClientId=self.client)
            if tex < 0:
                raise RuntimeError(f"PyBullet could not load the ground texture {path}")
            tile.textures[level] = tex
        p.changeVisualShape(tile.body_id, -1, textureUniqueId=tex, physicsClientId=self.client)
        tile.bound_level = level
        self.binds += 1

    def bind_for_view(self, camera_gsd_m: float, footprint_xy: np.ndarray | None = None) -> int:
        """Bind, on the tiles the footprint touches (all if None), the level matching camera_gsd_m.

        Returns how many tiles changed level.  No-op when LOD is off.
        """
        if not self.lod:
            return 0
        before = self.binds
        if footprint_xy is not None:
            fp = np.asarray(footprint_xy, dtype=float)
            lo, hi = fp.min(axis=0), fp.max(axis=0)
        for tile in self.tiles:
            if footprint_xy is not None:
                x0, y0, x1, y1 = tile.rect
                if hi[0] < x0 or lo[0] > x1 or hi[1] < y0 or lo[1] > y1:
                    continue
            self._bind(tile, lod_level(camera_gsd_m, self.field.gsd_m, tile.top_level))
        return self.binds - before
