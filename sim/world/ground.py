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

Why the nearest-sampling textures (TinyRenderer only): EGL (Mesa llvmpipe) filters the bound level
bilinearly, and trilinearly towards its own next mip level when the camera's pixel is larger than
the level's texel; TinyRenderer takes the one texel under each pixel centre.  Bound the same level,
TinyRenderer's images differed from EGL's by 3-6 grey levels per pixel (mean absolute difference)
at every GSD, enough to cost the network 0.01-0.08 image mIoU (python -m sim parity).  For a nearest-sampling renderer
the ground therefore binds, instead of level L, that level's bilinear interpolation (blended with
level L+1 by EGL's trilinear weight, see egl_mip_blend) resampled to texels up to NEAREST_UPSAMPLE
times finer: taking the nearest of those fine texels is EGL's filter evaluated at most 1/8 texel
from the pixel centre (measured about 1 grey level from EGL).  A nearest texture is never finer
than the field's own texels, so it holds at most as many texels as the full-resolution tile.

Texture orientation (measured for both renderers): UV (0, 0) is the texture image's bottom-left,
so with the tile's south-west corner at the bottom-left of its UV rectangle the image's top row
lands on the north edge, i.e. field row 0 at y = height_m.
"""
from __future__ import annotations

import math
from collections.abc import Iterable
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


def write_quad_mesh(path: Path, w_m: float, h_m: float, uv: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 1.0)) -> Path:
    """A quad mesh of w_m x h_m metres (south-west corner at the origin) showing the texture's
    uv rectangle (u0, v0, u1, v1), written atomically unless the file already holds it."""
    u0, v0, u1, v1 = uv
    text = _QUAD_OBJ.format(w=w_m, h=h_m, u0=u0, v0=v0, u1=u1, v1=v1)
    if not path.exists() or path.read_text() != text:
        with atomic_path(path) as tmp:
            tmp.write_text(text)
    return path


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


NEAREST_UPSAMPLE = 4  # nearest-sampling textures: texels up to this many times finer than level L's
BLEND_STEPS = 16  # trilinear weights of nearest-sampling textures are rounded to 1/BLEND_STEPS


def egl_mip_blend(ratio: float) -> float:
    """Weight of the next coarser mip level in the EGL renderer's trilinear filter, for a camera
    pixel `ratio` times the bound level's texel (0 when the texture is magnified, ratio <= 1).

    OpenGL's weight is frac(log2(ratio)); Mesa llvmpipe computes log2 of ratio**2 piecewise
    linearly (exponent + mantissa - 1) and halves it.  Measured on llvmpipe (least-squares fit of
    its renders to the two bilinear levels, independent of yaw): ratio 1.1, 1.2, 1.25, 1.4 give
    0.107, 0.222, 0.281, 0.467; this formula 0.105, 0.220, 0.281, 0.480 (exact log2: 0.14-0.49).
    """
    if not (ratio > 0) or not math.isfinite(ratio):
        raise ValueError(f"egl_mip_blend: ratio must be a finite number > 0, got {ratio!r}")
    r2 = ratio * ratio
    if r2 <= 1.0:
        return 0.0
    mantissa, exponent = math.frexp(r2)  # r2 = mantissa * 2**exponent, mantissa in [0.5, 1)
    return min(1.0, 0.5 * ((exponent - 1) + (2.0 * mantissa - 1.0)))


@dataclass(frozen=True)
class TextureVariant:
    """What a tile binds: LOD `level`, upsampled by `upsample` (bilinear), blended with level + 1
    by blend_q / BLEND_STEPS.  (level, 1, 0) is the plain level image."""

    level: int
    upsample: int = 1
    blend_q: int = 0

    @property
    def plain(self) -> bool:
        return self.upsample == 1 and self.blend_q == 0


def nearest_variant(
    camera_gsd_m: float, field_gsd_m: float, top_level: int, loaded: Iterable[TextureVariant] = ()
) -> TextureVariant:
    """The texture that makes a nearest-sampling renderer reproduce EGL's filtering of the LOD level
    lod_level() picks: its bilinear interpolation NEAREST_UPSAMPLE times finer (never finer than
    the field's own texels), blended towards the next level by EGL's trilinear weight.

    The weight is rounded to 1/BLEND_STEPS, except that a variant in `loaded` (of the same level)
    within one step is reused: flown altitudes scatter by centimetres, and a weight next to a
    rounding boundary would otherwise alternate between two textures (each a load and memory).
    """
    level = lod_level(camera_gsd_m, field_gsd_m, top_level)
    upsample = min(NEAREST_UPSAMPLE, 2**level)
    blend = egl_mip_blend(camera_gsd_m / (field_gsd_m * 2**level)) if level < top_level else 0.0
    exact = blend * BLEND_STEPS
    near = [v for v in loaded if (v.level, v.upsample) == (level, upsample) and abs(v.blend_q - exact) < 1.0]
    if near:
        return min(near, key=lambda v: (abs(v.blend_q - exact), v.blend_q))
    return TextureVariant(level, upsample, round(exact))


def make_nearest_texture(level_image: np.ndarray, next_level_image: np.ndarray | None, variant: TextureVariant) -> np.ndarray:
    """Texture of a non-plain variant: level_image's bilinear interpolation at `upsample` times its
    texels, blended with next_level_image's (the same padded tile at level + 1) by the variant's
    weight.  Both resizes span the whole padded tile, so the tile's UV rectangle stays exact."""
    h, w = level_image.shape[:2]
    size = (w * variant.upsample, h * variant.upsample)
    out = level_image if variant.upsample == 1 else cv2.resize(level_image, size, interpolation=cv2.INTER_LINEAR)
    if variant.blend_q:
        if next_level_image is None:
            raise ValueError(f"variant {variant} needs the next level's image")
        f = variant.blend_q / BLEND_STEPS
        nxt = cv2.resize(next_level_image, size, interpolation=cv2.INTER_LINEAR)
        out = cv2.addWeighted(out, 1.0 - f, nxt, f, 0.0)
    return np.ascontiguousarray(out)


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
        path = self.dir / f"t{self.max_tile_px}_r{tile.row}_c{tile.col}_g{self.field.gsd_m!r}.obj"
        return write_quad_mesh(path, w_m, h_m, texture_layout(tile).uv_rect())

    def path(self, tile: TileSpec, level: int) -> Path:
        """File of `tile` at `level`, built from the full-resolution field on first use."""
        path = self.dir / f"t{self.max_tile_px}p{TILE_PAD_PX}_r{tile.row}_c{tile.col}_L{level}.bmp"
        if not path.exists():
            padded = padded_tile_pixels(self.field.rgb, tile, texture_layout(tile))
            _write_atomic_bmp(path, make_level_image(padded, level))
        return path

    def variant_path(self, tile: TileSpec, variant: TextureVariant) -> Path:
        """File of `tile` as `variant` (the plain level file for a plain variant), built on first use
        from the cached level files."""
        if variant.plain:
            return self.path(tile, variant.level)
        path = self.dir / (
            f"t{self.max_tile_px}p{TILE_PAD_PX}_r{tile.row}_c{tile.col}_L{variant.level}"
            f"x{variant.upsample}b{variant.blend_q}of{BLEND_STEPS}.bmp"
        )
        if not path.exists():
            level_image = _read_rgb(self.path(tile, variant.level))
            nxt = _read_rgb(self.path(tile, variant.level + 1)) if variant.blend_q else None
            _write_atomic_bmp(path, make_nearest_texture(level_image, nxt, variant))
        return path


def _read_rgb(path: Path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise OSError(f"could not read texture {path}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


@dataclass
class GroundTile:
    """A tile's body in the client, its loaded textures per variant and the variant bound now."""

    spec: TileSpec
    body_id: int
    rect: tuple[float, float, float, float]
    top_level: int
    textures: dict[TextureVariant, int]
    bound: TextureVariant | None = None

    @property
    def bound_level(self) -> int:
        """LOD level of the bound texture (-1 before the first bind)."""
        return -1 if self.bound is None else self.bound.level


class Ground:
    """The field as textured static bodies in a PyBullet client, with per-tile LOD binding.

    nearest_sampling: the renderer samples textures nearest-neighbour (TinyRenderer); with LOD on,
    bind the textures that reproduce EGL's filtering (see nearest_variant).
    """

    def __init__(
        self,
        client: int,
        field: Field,
        cache_dir: Path | None = None,
        max_tile_px: int = MAX_TILE_PX,
        lod: bool = True,
        nearest_sampling: bool = False,
    ) -> None:
        self.client = client
        self.field = field
        self.lod = lod
        self.nearest_sampling = bool(nearest_sampling)
        self.cache = TextureCache(field, cache_dir, max_tile_px)
        self.binds = 0  # texture (re)binds so far; only texture changes cost one
        self._loaded: set[TextureVariant] = set()  # variants loaded on any tile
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
            self._bind(tile, TextureVariant(overview_level(spec) if lod else 0))

    @property
    def body_ids(self) -> list[int]:
        return [t.body_id for t in self.tiles]

    def variant_for(self, tile: GroundTile, camera_gsd_m: float) -> TextureVariant:
        """The texture `tile` binds for a camera of camera_gsd_m."""
        if self.nearest_sampling:
            return nearest_variant(camera_gsd_m, self.field.gsd_m, tile.top_level, self._loaded)
        return TextureVariant(lod_level(camera_gsd_m, self.field.gsd_m, tile.top_level))

    def _bind(self, tile: GroundTile, variant: TextureVariant) -> None:
        if tile.bound == variant:
            return
        tex = tile.textures.get(variant)
        if tex is None:
            path = self.cache.variant_path(tile.spec, variant)
            tex = p.loadTexture(str(path), physicsClientId=self.client)
            if tex < 0:
                raise RuntimeError(f"PyBullet could not load the ground texture {path}")
            tile.textures[variant] = tex
            self._loaded.add(variant)
        p.changeVisualShape(tile.body_id, -1, textureUniqueId=tex, physicsClientId=self.client)
        tile.bound = variant
        self.binds += 1

    def bind_for_view(self, camera_gsd_m: float, footprint_xy: np.ndarray | None = None) -> int:
        """Bind, on the tiles the footprint touches (all if None), the texture matching camera_gsd_m
        (see variant_for).

        Returns how many tiles changed texture.  No-op when LOD is off.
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
            self._bind(tile, self.variant_for(tile, camera_gsd_m))
        return self.binds - before
