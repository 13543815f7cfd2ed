"""Procedural sugar-beet field: the simulator's embedded default orthomosaic.

The field is painted in field pixel coordinates (u right/east, v down/south, see sim.core.field) in
three layers:

1. soil: a height field of clods and grooves (fractal noise at several octaves, ridged noise for
   drying cracks, drill slits along the rows, tractor wheel tracks with tread marks) shaded by a
   low sun, times an albedo of moist/dry patches, stones and per-pixel grain;
2. plants: sugar-beet rosettes in rows (individual convex leaf blades with petiole and midrib,
   lit and shaded halves, golden-angle phyllotaxis, gaps) and weeds of four kinds (broad-leaf
   rosettes, grass blades, cotyledon seedlings, dark crop-like dicots) placed by a cluster
   (Thomas) process whose parent intensity follows a weed density map, some inside the rows;
3. light: plant shadows on the soil, mild illumination variation and a slight optical blur.

The knobs are a FieldConfig; PRESETS names the useful ones (spec 'synthetic:SEED[:WxH][:PRESET]'):

- "patchy" (the default): a young, uneven commercial field, calibrated against the footprint
  statistics of the WeedMap sugar-beet fields (see tests/test_field_calibration.py): bare
  headlands at both row ends (with their own weeds and turning tracks, no drill slits), thin
  stands and emergence gaps where a smooth random field (range ~20 m) is high, a gentle vigour
  trend across the field, and aggregated weeds: an infestation field of ~25 m range that is zero
  on 78 % of the area, sparse weeds on the rest and discrete ragged patches of 0.5-6 m radius
  and log-uniform peak density where it is high, clumped at 0.4-1 m, scaled to a set weed
  pressure;
- "plots": the same with an experimental plot grid (blocks of 12 rows x 12 m between bare
  alleys, each with its own weed control factor and vigour), like the trials WeedMap was flown over;
- "classic": the generator as it was before presets (even stand, weeds in thresholded noise
  patches everywhere, no headlands); it reproduces those rasters bit for bit.

Plants are drawn into a uint8 "paint" raster whose value is a palette index; the label raster is
a lookup of that index, so labels are pixel-exact: a pixel's label is the class of whatever was
drawn last there.  Generation is deterministic in (seed, size, GSD, FieldConfig, GENERATOR_VERSION):
random streams 0-5 of the seed are generator v1's, the field-scale features draw from streams
of their own.
"""
from __future__ import annotations

import math
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from itertools import repeat
from pathlib import Path

import cv2
import numpy as np

from sim.core.classes import CLASS_NAMES, CROP, SOIL, WEED
from sim.core.field import Field
from sim.core.io import cache_dir as core_cache_dir
from sim.core.io import content_key, write_json_atomic
from sim.world.raster_cache import read_rasters, write_rasters

GENERATOR_VERSION = 1
DEFAULT_WIDTH_M = 60.0
DEFAULT_HEIGHT_M = 40.0
DEFAULT_GSD_M = 0.005
MAX_PIXELS = 400_000_000  # refuse absurd requests before allocating (the default is 96 Mpx)

# Palette layout of the paint raster: 0 bare soil, 1..99 crop shades, 100..199 weed shades
# (4 kinds x 25 shades), 200..209 stone shades (soil class).
_CROP_LO, _CROP_N = 1, 99
_WEED_LO, _WEED_KINDS, _WEED_SHADES = 100, 4, 25
_STONE_LO, _STONE_N = 200, 10
WEED_BROADLEAF, WEED_GRASS, WEED_SEEDLING, WEED_DARK_DICOT = 0, 1, 2, 3
_SHIFT = 3  # sub-pixel bits for cv2 drawing
_ONE = 1 << _SHIFT


@dataclass(frozen=True)
class FieldConfig:
    """Knobs of the generator (metres unless named otherwise).  Part of the cache key.

    The defaults are the "patchy" preset, the default field; PRESETS holds the named presets
    (`preset_config(name)`).  A zero or empty value switches a field-scale feature off: the
    "classic" preset has all of them off and reproduces generator v1 bit for bit.
    """

    preset: str = "patchy"  # the name the field and its source carry
    row_spacing_m: float = 0.50
    row_angle_max_deg: float = 3.0  # the field's row direction is drawn from +-this around east
    row_wander_m: float = 0.04  # amplitude of the slow lateral wander of all rows
    seeder_rows: int = 12  # rows sown in one pass; passes are offset from each other
    seeder_pass_jitter_m: float = 0.03
    plant_spacing_m: float = 0.21
    plant_spacing_jitter: float = 0.22  # relative standard deviation of in-row spacing
    plant_lateral_jitter_m: float = 0.012
    gap_probability: float = 0.09  # missing plant probability (gaps come in runs)
    plant_diameter_m: tuple[float, float] = (0.05, 0.23)  # a young crop (classic: 0.05-0.27)
    plant_size_mean: float = 0.62  # relative plant size: mean + vigor x smooth field + sd x noise
    plant_size_vigor: float = 0.2  # classic: 0.13
    plant_size_sd: float = 0.17
    tramline_rows: int = 24  # a pair of wheel tracks every this many rows
    track_width_m: float = 0.38
    track_gauge_m: float = 1.5
    # stand (off when stand_loss_max is 0): plants are lost (emergence gaps, thin stands) where a
    # smooth random field of this range exceeds its (1 - stand_loss_fraction) quantile, up to
    # stand_loss_max of them; the survivors there are smaller by up to stand_size_loss
    stand_range_m: float = 20.0
    stand_loss_fraction: float = 0.45
    stand_loss_max: float = 0.85
    stand_size_loss: float = 0.3
    vigor_trend: float = 0.5  # relative plant size gradient end to end across the field (soil, drainage), random direction
    # bare headlands at both ends of the rows (west and east), drawn from this width range and
    # capped at headland_max_share of the field width each; (0, 0): none
    headland_m: tuple[float, float] = (4.0, 8.0)
    headland_max_share: float = 0.13
    headland_weed_density_m2: float = 20.0  # weeds per m^2 on the headlands (times a smooth field)
    # weeds.  "classic": thresholded noise patches (weed_patch_fraction, weed_patch_density_m2)
    # plus sparse areas; "patchy": a smooth infestation field of range weed_range_m, zero on
    # weed_free_fraction of the area, sparse weeds where it is positive and discrete patches of
    # log-uniform radius and peak density, placed where it is high
    weed_model: str = "patchy"
    weed_patch_fraction: float = 0.28  # classic: share of the area inside dense weed patches
    weed_patch_density_m2: float = 180.0  # classic: weeds per m^2 at the core of a patch
    weed_sparse_density_m2: float = 100.0  # weeds per m^2 in the sparse areas (patchy: at one unit of infestation; classic: 4)
    weed_sparse_fraction: float = 0.55  # classic: share of the area with sparse weeds; the rest is weed-free
    weed_range_m: float = 25.0
    weed_free_fraction: float = 0.78
    weed_background_m2: float = 0.1  # a rare stray weed anywhere
    # patchy, > 0: the density is scaled towards this field mean (the weed pressure) by a factor
    # clipped to [0.5, 2], which evens out the seeds of a large field and leaves a small one its luck
    weed_mean_density_m2: float = 50.0
    weed_patches_ha: float = 50.0
    weed_patch_radius_m: tuple[float, float] = (0.5, 6.0)
    weed_patch_peak_m2: tuple[float, float] = (150.0, 1500.0)
    weed_in_row_fraction: float = 0.2  # weeds snapped into a crop row (classic: 0.3)
    weed_diameter_m: tuple[float, float] = (0.01, 0.10)  # classic: 0.01-0.08
    # parent shares of broad-leaf rosettes, grass, cotyledon seedlings (in clusters of ~10) and
    # dark crop-like dicots (classic: 0.32, 0.22, 0.26, 0.20: half of all weeds are seedlings)
    weed_kind_weights: tuple[float, float, float, float] = (0.38, 0.24, 0.12, 0.26)
    weed_clumping: float = 0.5  # patchy: log-amplitude of the 0.4-1 m clumping of weed density
    # experimental plots (off when plot_length_m is 0): blocks of plot_rows rows x plot_length_m
    # between the headlands, separated by bare alleys across the rows; each plot draws a weed
    # control factor from plot_weed_factors and a crop vigour offset (sd plot_vigor_sd)
    plot_length_m: float = 0.0
    plot_rows: int = 12
    plot_alley_m: float = 1.2
    plot_weed_factors: tuple[float, ...] = (0.05, 0.25, 1.0, 1.0, 2.0)
    plot_vigor_sd: float = 0.1
    stones_m2: float = 5.0
    sun_azimuth_deg: float | None = None  # None: drawn from the seed


DEFAULT_PRESET = "patchy"
PRESETS: dict[str, FieldConfig] = {
    # generator v1 as it was: even weeds and stand, no headlands (synthetic:SEED before presets)
    "classic": FieldConfig(
        preset="classic", plant_diameter_m=(0.05, 0.27), plant_size_vigor=0.13, stand_loss_max=0.0, vigor_trend=0.0,
        headland_m=(0.0, 0.0), headland_weed_density_m2=0.0, weed_model="classic", weed_sparse_density_m2=4.0,
        weed_mean_density_m2=0.0, weed_diameter_m=(0.01, 0.08), weed_kind_weights=(0.32, 0.22, 0.26, 0.20),
        weed_in_row_fraction=0.3,
    ),
    # the default: a young, uneven commercial field (headlands, thin stands, aggregated weeds)
    "patchy": FieldConfig(),
    # the default plus an experimental plot grid with different weed control and vigour
    "plots": FieldConfig(preset="plots", plot_length_m=12.0),
}


def preset_config(name: str) -> FieldConfig:
    """The FieldConfig of a named preset; ValueError naming the known ones otherwise."""
    if name not in PRESETS:
        raise ValueError(f"unknown procedural field preset {name!r}: known presets are {', '.join(sorted(PRESETS))}")
    return PRESETS[name]


def _config(config: FieldConfig | str | None) -> FieldConfig:
    if config is None:
        return PRESETS[DEFAULT_PRESET]
    if isinstance(config, str):
        return preset_config(config)
    if not isinstance(config, FieldConfig):
        raise TypeError(f"config must be a FieldConfig, a preset name or None, got {type(config).__name__}")
    c = config
    problems = []
    if c.weed_model not in ("classic", "patchy"):
        problems.append(f"weed_model must be 'classic' or 'patchy', got {c.weed_model!r}")
    for name in ("weed_free_fraction", "stand_loss_fraction", "stand_loss_max", "headland_max_share"):
        if not 0.0 <= getattr(c, name) <= 1.0:
            problems.append(f"{name} must be in [0, 1], got {getattr(c, name)!r}")
    for name, positive in (("headland_m", False), ("weed_patch_radius_m", True), ("weed_patch_peak_m2", True)):
        lo, hi = getattr(c, name)
        if not ((lo > 0 if positive else lo >= 0) and lo <= hi):
            problems.append(f"{name} must be a range ({'0 <' if positive else '0 <='} lo <= hi), got {getattr(c, name)!r}")
    if len(c.weed_kind_weights) != 4 or min(c.weed_kind_weights) < 0 or sum(c.weed_kind_weights) <= 0:
        problems.append(f"weed_kind_weights must be 4 weights >= 0 with a positive sum, got {c.weed_kind_weights!r}")
    if c.plot_length_m > 0 and (c.plot_rows < 1 or c.plot_alley_m < 0 or not c.plot_weed_factors):
        problems.append("plots need plot_rows >= 1, plot_alley_m >= 0 and at least one plot_weed_factors value")
    if problems:
        raise ValueError("bad FieldConfig: " + "; ".join(problems))
    return c


# --------------------------------------------------------------------------------------------
# noise
#
# A grid noise is drawn (the random numbers) separately from its interpolation to the raster
# (memory: a float32 raster per noise), so that the generator can draw everything in generator
# v1's order and interpolate each raster only when it is needed, with few of them alive at once.


class _Noise:
    """The random draws of one grid noise; get() interpolates it (float32, ~zero mean, unit std)."""

    __slots__ = ("white", "grid", "big_size", "oy", "ox", "shape")

    def __init__(self, rng: np.random.Generator, shape: tuple[int, int], cell_px: float) -> None:
        h, w = shape
        self.shape = shape
        self.white = self.grid = None
        if cell_px <= 1.0:
            self.white = rng.standard_normal((h, w), dtype=np.float32)
            return
        gh, gw = int(math.ceil(h / cell_px)) + 3, int(math.ceil(w / cell_px)) + 3
        grid = rng.standard_normal((gh, gw), dtype=np.float32)
        grid *= np.float32(1.0 / 0.86)  # bicubic interpolation of unit-variance cells has std ~0.86
        big_w, big_h = int(round(gw * cell_px)), int(round(gh * cell_px))
        self.grid, self.big_size = grid, (big_w, big_h)
        self.oy = int(rng.integers(0, max(1, big_h - h)))
        self.ox = int(rng.integers(0, max(1, big_w - w)))

    def get(self) -> np.ndarray:
        """The raster: a fresh array or a view of one (rows stay contiguous), the caller's to modify; once."""
        if self.grid is None:
            out, self.white = self.white, None
            return out
        h, w = self.shape
        big = cv2.resize(self.grid, self.big_size, interpolation=cv2.INTER_CUBIC)
        self.grid = None
        return big[self.oy : self.oy + h, self.ox : self.ox + w]  # a view: no copy


def _grid_noise(rng: np.random.Generator, shape: tuple[int, int], cell_px: float) -> np.ndarray:
    """Smooth random field (float32, ~zero mean, unit std) with features about cell_px across."""
    return _Noise(rng, shape, cell_px).get()


def _draw_fbm(rng: np.random.Generator, shape: tuple[int, int], cells_px: list[float], weights: list[float]) -> list[tuple[_Noise, np.float32]]:
    norm = 1.0 / math.sqrt(sum(w * w for w in weights))
    return [(_Noise(rng, shape, cell), np.float32(weight * norm)) for cell, weight in zip(cells_px, weights)]


def _sum_fbm(terms: list[tuple[_Noise, np.float32]], contiguous: bool = True) -> np.ndarray:
    """Sum of the weighted grid noises, interpolated one at a time (each term's raster is freed after it)."""
    total = None
    for noise, weight in terms:
        g = noise.get()
        g *= weight  # g is a fresh array (or a view of one): scale in place
        if total is None:
            total = np.array(g, dtype=np.float32, copy=True) if contiguous and not g.flags.c_contiguous else g
        else:
            total += g
        del g
    return total


def _fbm(rng: np.random.Generator, shape: tuple[int, int], cells_px: list[float], weights: list[float]) -> np.ndarray:
    """Sum of grid noises (fractal noise), normalised to unit std."""
    return _sum_fbm(_draw_fbm(rng, shape, cells_px, weights))


def _upsample(img: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    return cv2.resize(img, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)


# Rasters of the full field (96 Mpx by default) are combined in strips of rows: every step is a
# per-pixel operation or a filter of small vertical reach that treats every row alike, so a strip
# (with the rows its filter reaches above and below) gives exactly the pixels of the whole raster,
# while the temporaries stay small (memory, not arithmetic, is what a raster step costs).
_STRIP_BYTES = 1 << 21


def _strips(n_rows: int, row_bytes: int, min_rows: int = 8):
    """(y0, y1) row ranges of about _STRIP_BYTES each, covering 0..n_rows."""
    step = max(min_rows, _STRIP_BYTES // max(1, row_bytes))
    for y0 in range(0, n_rows, step):
        yield y0, min(n_rows, y0 + step)


def _filter_in_place(img: np.ndarray, filt, reach: int, combine=None) -> None:
    """img[:] = filt(img) (or combine(img, filt(img), y0, y1) per strip), strip by strip, in place.

    filt is a filter of vertical reach <= `reach` rows that handles every row alike (a separable
    blur with the raster's own borders); each strip is filtered together with `reach` original rows
    above and below it, the ones above kept from before they were overwritten.
    """
    h = img.shape[0]
    above = img[:0].copy()  # the original rows just above the current strip
    for y0, y1 in _strips(h, img[:1].nbytes, min_rows=max(8, reach)):  # strips of >= reach rows (but the last)
        src = np.concatenate([above, img[y0 : min(h, y1 + reach)]])
        top = len(above)
        out = filt(src)[top : top + y1 - y0]
        if combine is not None:
            out = combine(src[top : top + y1 - y0], out, y0, y1)
        above = img[max(y0, y1 - reach) : y1].copy()
        img[y0:y1] = out


def _sample(grid: np.ndarray, u: np.ndarray, v: np.ndarray, full_shape: tuple[int, int]) -> np.ndarray:
    """Values of a low-resolution grid covering the full raster at full-raster pixel positions."""
    gh, gw = grid.shape
    iu = np.clip((u * (gw / full_shape[1])).astype(np.int64), 0, gw - 1)
    iv = np.clip((v * (gh / full_shape[0])).astype(np.int64), 0, gh - 1)
    return grid[iv, iu]


# --------------------------------------------------------------------------------------------
# palette


def _lerp_colours(dark: tuple[int, int, int], mid: tuple[int, int, int], light: tuple[int, int, int], n: int) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)[:, None]
    lo, mi, hi = (np.array(c, float) for c in (dark, mid, light))
    return np.where(t < 0.5, lo + (mi - lo) * (t / 0.5), mi + (hi - mi) * ((t - 0.5) / 0.5))


def _palette() -> tuple[np.ndarray, np.ndarray]:
    """RGB colour and class for every paint value (256 x 3 uint8, 256 uint8)."""
    rgb = np.zeros((256, 3), float)
    cls = np.full(256, SOIL, np.uint8)
    # sugar beet: a fairly dark, slightly bluish green, bright where leaves catch the light
    rgb[_CROP_LO : _CROP_LO + _CROP_N] = _lerp_colours((40, 60, 36), (80, 110, 62), (142, 166, 110), _CROP_N)
    cls[_CROP_LO : _CROP_LO + _CROP_N] = CROP
    weeds = [
        ((48, 62, 40), (98, 118, 78), (160, 176, 132)),  # broad-leaf (Chenopodium-like, mealy grey-green)
        ((58, 74, 30), (108, 128, 52), (170, 182, 96)),  # grass (yellow-green)
        ((46, 80, 30), (84, 128, 50), (150, 190, 96)),  # seedlings (light fresh green)
        ((30, 50, 26), (66, 98, 48), (122, 150, 88)),  # dark dicot, close to the crop
    ]
    for k, (dark, mid, light) in enumerate(weeds):
        lo = _WEED_LO + k * _WEED_SHADES
        rgb[lo : lo + _WEED_SHADES] = _lerp_colours(dark, mid, light, _WEED_SHADES)
        cls[lo : lo + _WEED_SHADES] = WEED
    rgb[_STONE_LO : _STONE_LO + _STONE_N] = _lerp_colours((120, 112, 100), (175, 168, 156), (225, 222, 212), _STONE_N)
    return np.clip(rgb, 0, 255).astype(np.uint8), cls


def _crop_paint(shade: np.ndarray) -> np.ndarray:
    return (_CROP_LO + np.clip(np.rint(shade * (_CROP_N - 1)), 0, _CROP_N - 1)).astype(np.int64)


def _weed_paint(kind: np.ndarray, shade: np.ndarray) -> np.ndarray:
    s = np.clip(np.rint(shade * (_WEED_SHADES - 1)), 0, _WEED_SHADES - 1).astype(np.int64)
    return _WEED_LO + kind.astype(np.int64) * _WEED_SHADES + s


# --------------------------------------------------------------------------------------------
# geometry


@dataclass(frozen=True)
class _Rows:
    """Analytic crop-row lines: across(k, along) in full-raster pixels."""

    theta: float  # row direction in the pixel frame (u, v)
    c0: float
    spacing: float
    offsets: np.ndarray  # per-row lateral offset (pass offsets + small per-row jitter)
    wander_amp: np.ndarray
    wander_len: np.ndarray
    wander_phase: np.ndarray
    a_min: float
    a_max: float

    def to_uv(self, a: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ct, st = math.cos(self.theta), math.sin(self.theta)
        return a * ct - c * st, a * st + c * ct

    def to_ac(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ct, st = math.cos(self.theta), math.sin(self.theta)
        return u * ct + v * st, -u * st + v * ct

    def wander(self, a: np.ndarray) -> np.ndarray:
        a = np.asarray(a, float)
        out = np.zeros_like(a)
        for amp, length, phase in zip(self.wander_amp, self.wander_len, self.wander_phase):
            out += amp * np.sin(2.0 * math.pi * a / length + phase)
        return out

    def across(self, k: np.ndarray, a: np.ndarray) -> np.ndarray:
        k = np.asarray(k)
        return self.c0 + k * self.spacing + self.offsets[np.clip(k, 0, len(self.offsets) - 1)] + self.wander(a)

    def nearest_row(self, a: np.ndarray, c: np.ndarray) -> np.ndarray:
        k = np.rint((c - self.c0 - self.wander(a)) / self.spacing).astype(np.int64)
        return np.clip(k, 0, len(self.offsets) - 1)


def _make_rows(rng: np.random.Generator, cfg: FieldConfig, w: int, h: int, gsd: float) -> _Rows:
    theta = math.radians(rng.uniform(-cfg.row_angle_max_deg, cfg.row_angle_max_deg))
    ct, st = math.cos(theta), math.sin(theta)
    corners = np.array([[0, 0], [w, 0], [0, h], [w, h]], float)
    a = corners[:, 0] * ct + corners[:, 1] * st
    c = -corners[:, 0] * st + corners[:, 1] * ct
    spacing = cfg.row_spacing_m / gsd
    c_lo, c_hi = c.min() - spacing, c.max() + spacing
    n_rows = int(math.ceil((c_hi - c_lo) / spacing)) + 1
    c0 = c_lo + rng.uniform(0.0, spacing)
    n_pass = n_rows // max(1, cfg.seeder_rows) + 1
    pass_off = rng.normal(0.0, cfg.seeder_pass_jitter_m / gsd, n_pass)
    offsets = pass_off[np.arange(n_rows) // max(1, cfg.seeder_rows)] + rng.normal(0.0, 0.004 / gsd, n_rows)
    amp = np.array([cfg.row_wander_m, 0.35 * cfg.row_wander_m]) / gsd
    length = np.array([rng.uniform(18.0, 40.0), rng.uniform(4.0, 9.0)]) / gsd
    phase = rng.uniform(0.0, 2.0 * math.pi, 2)
    return _Rows(theta, c0, spacing, offsets, amp, length, phase, a.min() - spacing, a.max() + spacing)


@dataclass(frozen=True)
class _Layout:
    """Field-scale structure of the non-classic presets (full-raster pixels): bare headlands at
    the west and east ends of the rows and an optional plot grid between them."""

    west_px: float  # crop-free west headland: u < west_px (+ a per-row jitter)
    east_px: float  # crop-free east headland: u > east_px (+ a per-row jitter)
    row_jitter: np.ndarray  # (n_rows, 2) per-row shift of the west / east sowing ends, px
    plot_len_px: float  # 0: no plots
    plot_period_px: float
    plot_rows: int
    plot_k0: int
    plot_weed: np.ndarray  # (n_along, n_across) weed control factor per plot
    plot_vigor: np.ndarray  # (n_along, n_across) relative plant size offset per plot
    trend: tuple[float, float, float]  # plant size offset = gu * u + gv * v + g0 (a plane, vigor_trend end to end)

    @property
    def has_plots(self) -> bool:
        return self.plot_len_px > 0

    def headland(self, u: np.ndarray, k: np.ndarray | None = None) -> np.ndarray:
        """Whether points (u px, optionally of row k) lie on a headland."""
        if k is None:
            return (u < self.west_px) | (u > self.east_px)
        kk = np.clip(k, 0, len(self.row_jitter) - 1)
        return (u < self.west_px + self.row_jitter[kk, 0]) | (u > self.east_px + self.row_jitter[kk, 1])

    def alley(self, u: np.ndarray) -> np.ndarray:
        """Whether points lie in a bare alley between plots (never on a headland)."""
        if not self.has_plots:
            return np.zeros(np.shape(u), bool)
        x = np.asarray(u, float) - self.west_px
        return (x >= 0) & (u <= self.east_px) & (np.mod(x, self.plot_period_px) >= self.plot_len_px)

    def plot_index(self, u: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        na, nk = self.plot_weed.shape
        ia = np.clip(np.floor((np.asarray(u, float) - self.west_px) / self.plot_period_px).astype(np.int64), 0, na - 1)
        ik = np.clip(np.floor_divide(np.asarray(k, np.int64) - self.plot_k0, self.plot_rows), 0, nk - 1)
        return ia, ik


def _make_layout(rng: np.random.Generator, cfg: FieldConfig, rows: _Rows, h: int, w: int, gsd: float) -> _Layout:
    lo, hi = cfg.headland_m
    cap = cfg.headland_max_share * w * gsd
    west = min(cap, rng.uniform(lo, hi)) / gsd if hi > 0 else -1e9
    east = w - min(cap, rng.uniform(lo, hi)) / gsd if hi > 0 else 1e9
    n_rows = len(rows.offsets)
    jitter = rng.normal(0.0, 0.12 / gsd, (n_rows, 2)) if hi > 0 else np.zeros((n_rows, 2))
    if cfg.plot_length_m > 0:
        plot_len = cfg.plot_length_m / gsd
        period = plot_len + cfg.plot_alley_m / gsd
        span = (min(east, w) - max(west, 0.0))
        na = max(1, int(math.ceil(span / period)))
        nk = n_rows // max(1, cfg.plot_rows) + 2
        k0 = int(rng.integers(0, max(1, cfg.plot_rows))) - cfg.plot_rows
        factors = np.asarray(cfg.plot_weed_factors or (1.0,), float)
        weed = rng.choice(factors, size=(na, nk))
        vigor = rng.normal(0.0, cfg.plot_vigor_sd, (na, nk))
        west_eff = max(west, 0.0)
    else:
        plot_len = period = 0.0
        k0, weed, vigor = 0, np.ones((1, 1)), np.zeros((1, 1))
        west_eff = west
    ang = rng.uniform(0.0, 2.0 * math.pi)
    du, dv = math.cos(ang), math.sin(ang)
    extent = abs(du) * w + abs(dv) * h  # the field's length along the trend direction
    gu, gv = cfg.vigor_trend * du / extent, cfg.vigor_trend * dv / extent
    trend = (gu, gv, -0.5 * (gu * w + gv * h))
    return _Layout(float(west_eff), float(east), jitter, float(plot_len), float(period), max(1, cfg.plot_rows), k0, weed, vigor,
                   trend)


def _stand_loss(rng: np.random.Generator, cfg: FieldConfig, h: int, w: int, gsd: float) -> np.ndarray:
    """Share of plants lost on a 0.25 m grid: smooth thin-stand areas with emergence gaps in them."""
    cell = 0.25
    gh, gw = max(4, int(math.ceil(h * gsd / cell))), max(4, int(math.ceil(w * gsd / cell)))
    rc = cfg.stand_range_m / cell
    z = _fbm(rng, (gh, gw), [rc, 0.35 * rc, 1.5 / cell], [1.0, 0.5, 0.45])
    t = float(np.quantile(z, 1.0 - cfg.stand_loss_fraction))  # this field's quantile: the share holds on every seed
    return (cfg.stand_loss_max * np.clip((z - t) / 0.9, 0.0, 1.0) ** 0.7).astype(np.float32)


def _leaf_polygons(
    cu: np.ndarray, cv: np.ndarray, ang: np.ndarray, start: np.ndarray, length: np.ndarray,
    width: np.ndarray, widest: np.ndarray, n_side: int = 7, rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Convex leaf blades as polygons and their lit halves: n x 2 (blade, half) x (2 n_side + 4) x 2, int32
    fixed point (_SHIFT bits).

    A blade runs along its axis from `start` to `start + length` from the plant centre; its
    half-width follows two half-ellipses that meet at the widest point (fraction `widest` of the
    length), so the outline is convex and fillConvexPoly fills it exactly.  Its lit half is the
    left outline and the axis.
    """
    t = np.linspace(0.0, 1.0, n_side + 2)[None, :]  # includes base and tip
    wd = widest[:, None]
    prof = np.where(
        t < wd,
        np.sqrt(np.clip(1.0 - ((wd - t) / wd) ** 2, 0.0, 1.0)),
        np.sqrt(np.clip(1.0 - ((t - wd) / (1.0 - wd)) ** 2, 0.0, 1.0)),
    )
    s = start[:, None] + t * length[:, None]
    hw = 0.5 * width[:, None] * prof
    if rng is not None:  # wavy, irregular margins
        hw = hw * rng.uniform(0.8, 1.12, hw.shape)
    ca, sa = np.cos(ang)[:, None], np.sin(ang)[:, None]
    # axis point + normal offset
    ax_u, ax_v = cu[:, None] + s * ca, cv[:, None] + s * sa
    nu, nv = -sa, ca
    du, dv = hw * nu, hw * nv
    k = n_side + 2
    out = np.empty((len(cu), 2, 2 * k, 2), np.int32)
    out[:, 0, :k, 0] = _fixed(ax_u + du)  # left outline, base to tip
    out[:, 0, :k, 1] = _fixed(ax_v + dv)
    out[:, 0, k:, 0] = _fixed(ax_u - du)[:, ::-1]  # right outline, tip to base
    out[:, 0, k:, 1] = _fixed(ax_v - dv)[:, ::-1]
    out[:, 1, :k] = out[:, 0, :k]
    out[:, 1, k:, 0] = _fixed(ax_u)[:, ::-1]  # the axis, tip to base
    out[:, 1, k:, 1] = _fixed(ax_v)[:, ::-1]
    return out


def _fixed(x: np.ndarray) -> np.ndarray:
    """Pixel coordinates in fixed point (_SHIFT fractional bits), as integral floats."""
    x = x * _ONE
    return np.rint(x, out=x)


def _to_fixed(pts: np.ndarray) -> np.ndarray:
    return np.rint(pts * _ONE).astype(np.int32)


def _draw_blades(paint: np.ndarray, blades: np.ndarray, col_full: np.ndarray, col_half: np.ndarray) -> None:
    """Fill each blade (_leaf_polygons) and then its lit half where that has another colour, in order."""
    keep = np.ones(blades.shape[:2], bool)
    keep[:, 1] = col_half != col_full
    cols = np.stack([col_full, col_half], axis=1)[keep].tolist()
    deque(map(cv2.fillConvexPoly, repeat(paint), blades[keep], cols, repeat(cv2.LINE_8), repeat(_SHIFT)), maxlen=0)


def _draw_lines(paint: np.ndarray, p0: np.ndarray, p1: np.ndarray, col: np.ndarray, thickness: np.ndarray | int = 1) -> None:
    a, b = _to_fixed(p0), _to_fixed(p1)
    a, b = zip(a[:, 0].tolist(), a[:, 1].tolist()), zip(b[:, 0].tolist(), b[:, 1].tolist())  # points as (x, y) tuples
    th = np.broadcast_to(np.asarray(thickness, np.int64), (len(col),)).tolist()
    deque(map(cv2.line, repeat(paint), a, b, col.tolist(), th, repeat(cv2.LINE_8), repeat(_SHIFT)), maxlen=0)


# --------------------------------------------------------------------------------------------
# layers


def _sun(rng: np.random.Generator, cfg: FieldConfig) -> tuple[float, float]:
    """Unit vector (u, v) in the pixel frame pointing from the ground towards the sun."""
    az = cfg.sun_azimuth_deg if cfg.sun_azimuth_deg is not None else rng.uniform(110.0, 250.0)
    a = math.radians(az)  # azimuth clockwise from north; north is -v, east is +u
    return math.sin(a), -math.cos(a)


def _soil_and_light(
    rng: np.random.Generator, cfg: FieldConfig, rows: _Rows, h: int, w: int, gsd: float, sun: tuple[float, float],
    layout: _Layout | None = None,
) -> "_SoilLight":
    """Soil colour, soil brightness and plant brightness (see _SoilLight): draws all of rng's numbers.

    Brightness rasters are uint8 with 128 = 1.0.  With a layout, the drill slits stop at the
    headlands and alleys, and the headlands get turning tracks along them.
    """
    # work resolution about 1 cm/px for the soil relief
    f = max(1, int(round(0.01 / gsd)))
    hh, ww = max(8, int(math.ceil(h / f))), max(8, int(math.ceil(w / f)))
    wpx = gsd * f  # metres per work pixel
    f32 = np.float32
    # low resolution (~25 cm/px) fields: moisture, dryness, illumination
    lh, lw = max(4, int(math.ceil(h * gsd / 0.25))), max(4, int(math.ceil(w * gsd / 0.25)))
    m = _fbm(rng, (lh, lw), [40.0, 14.0, 5.0], [1.0, 0.6, 0.3])  # 10 m, 3.5 m, 1.2 m
    moist = np.clip(0.5 + 0.22 * m, 0.0, 1.0)
    dry_cracks = np.clip(0.55 - 0.6 * m, 0.15, 1.0)
    illum = 1.0 + 0.045 * _fbm(rng, (lh, lw), [60.0, 20.0], [1.0, 0.5])
    gy, gx = np.mgrid[0:lh, 0:lw].astype(np.float32)
    illum += (0.02 * (gx / lw - 0.5) * rng.choice([-1.0, 1.0])).astype(np.float32)

    # relief at work resolution: clods (thresholded small-scale noise), fine crumbs, cracks.  The
    # noises are drawn now (generator v1's order of draws) and interpolated below, one at a time.
    rel_noise = _draw_fbm(rng, (hh, ww), [0.008 / wpx, 0.02 / wpx], [0.7, 1.0])
    clod_noise = _draw_fbm(rng, (hh, ww), [0.015 / wpx, 0.04 / wpx, 0.12 / wpx], [1.0, 0.6, 0.3])
    broad_noise = _Noise(rng, (hh, ww), 0.4 / wpx)
    crack_noise = [_draw_cracks(rng, (hh, ww), 0.12 / wpx), _draw_cracks(rng, (hh, ww), 0.3 / wpx)]

    # drill slits and wheel tracks (with tread bars) drawn as lines along the rows
    slits = np.zeros((hh, ww), np.uint8)
    tracks = np.zeros((hh, ww), np.uint8)
    tread = np.zeros((hh, ww), np.uint8)
    a_s = np.linspace(rows.a_min, rows.a_max, max(8, int((rows.a_max - rows.a_min) / (1.0 / gsd)) + 2))
    slit_th = max(1, int(round(0.025 / wpx)))
    track_w = cfg.track_width_m / gsd
    tram_start = int(rng.integers(0, max(1, cfg.tramline_rows)))
    bar_a = np.arange(rows.a_min, rows.a_max, 0.09 / gsd)
    for k in range(len(rows.offsets)):
        c = rows.across(np.full(len(a_s), k), a_s)
        u, v = rows.to_uv(a_s, c)
        cv2.polylines(slits, [_to_fixed(np.stack([u / f, v / f], axis=-1))], False, 255, slit_th, cv2.LINE_8, _SHIFT)
        if cfg.tramline_rows > 0 and (k - tram_start) % cfg.tramline_rows == 0:
            for off in (0.5 * rows.spacing, 0.5 * rows.spacing + cfg.track_gauge_m / gsd):
                u, v = rows.to_uv(a_s, c + off)
                th = max(1, int(round(track_w / f)))
                cv2.polylines(tracks, [_to_fixed(np.stack([u / f, v / f], axis=-1))], False, 255, th, cv2.LINE_8, _SHIFT)
                # chevron tread bars across the track
                cb = rows.across(np.full(len(bar_a), k), bar_a) + off
                p0 = np.stack(rows.to_uv(bar_a, cb - 0.45 * track_w), axis=-1) / f
                pm = np.stack(rows.to_uv(bar_a + 0.25 * track_w, cb), axis=-1) / f
                p1 = np.stack(rows.to_uv(bar_a, cb + 0.45 * track_w), axis=-1) / f
                bars = np.stack([p0, pm, p1], axis=1)
                cv2.polylines(tread, list(_to_fixed(bars)), False, 255, max(1, int(round(0.02 / wpx))), cv2.LINE_8, _SHIFT)
    if layout is not None:
        _headland_soil(layout, cfg, slits, tracks, f, gsd)
    slits = cv2.GaussianBlur(slits, (0, 0), max(0.8, 0.015 / wpx))
    tracks = cv2.GaussianBlur(tracks, (0, 0), max(0.8, 0.04 / wpx))
    tread = cv2.GaussianBlur(tread, (0, 0), 0.8)

    # height -> shading by the sun; albedo: clods lighter, cracks and tracks darker.  Per pixel:
    #   smooth = 1 - 0.6 tracks_f
    #   height = rel smooth - 1.2 cracks - 0.6 slits_f + tread_f
    #   albedo = clods smooth 0.16 + 0.05 rel + 0.05 broad - 0.55 cracks - 0.12 tracks_f - 0.10 slits_f + 0.12 tread_f + 0.93
    #   soil = (1 + d/du height 0.035 sun_u + d/dv height 0.035 sun_v) albedo illum   (Sobel derivatives)
    # in float32 in this order of operations, accumulated strip by strip as the noises come in.
    work_row = ww * 4
    crack_q = [_crack_index(n, 0.045) for n in crack_noise]  # uint8 (24 MB by default) rather than float32
    rel = _sum_fbm(rel_noise, contiguous=False)
    rel *= f32(0.35)
    clods = _sum_fbm(clod_noise, contiguous=False)
    clods -= f32(0.35)
    clods *= f32(1.6)
    np.clip(clods, 0.0, 1.0, out=clods)
    rel += clods
    height = np.empty((hh, ww), np.float32)
    albedo = clods
    for y0, y1 in _strips(hh, work_row):
        tf = tracks[y0:y1].astype(np.float32)
        tf *= f32(1.0 / 255.0)
        smooth = f32(1.0) - f32(0.6) * tf
        r = rel[y0:y1]
        np.multiply(r, smooth, out=height[y0:y1])
        a = albedo[y0:y1]
        a *= smooth
        a *= f32(0.16)
        a += f32(0.05) * r
    del rel, clods, r, a, tf, smooth  # (the loop's views keep their arrays alive)
    broad = broad_noise.get()
    for y0, y1 in _strips(hh, work_row):
        albedo[y0:y1] += f32(0.05) * broad[y0:y1]
    del broad
    lut = _crack_lut()
    dry_w = _upsample(dry_cracks, (hh, ww))
    for y0, y1 in _strips(hh, work_row):
        cracks = cv2.LUT(crack_q[0][y0:y1], lut)
        np.maximum(cracks, f32(0.8) * cv2.LUT(crack_q[1][y0:y1], lut), out=cracks)
        cracks *= dry_w[y0:y1]
        sf, tf, rf = _lines_f(slits, tracks, tread, y0, y1)
        hs = height[y0:y1]
        hs -= f32(1.2) * cracks
        hs -= f32(0.6) * sf
        hs += rf
        a = albedo[y0:y1]
        a -= f32(0.55) * cracks
        a -= f32(0.12) * tf
        a -= f32(0.10) * sf
        a += f32(0.12) * rf
        a += f32(0.93)
    del crack_q, dry_w, slits, tracks, tread, cracks, sf, tf, rf, hs, a
    illum_w = _upsample(illum, (hh, ww))
    soil_b8 = np.empty((hh, ww), np.uint8)  # saturates at 255 = 2.0
    for y0, y1 in _strips(hh, work_row):
        lo, hi = max(0, y0 - 1), min(hh, y1 + 1)  # the 3x3 Sobel reaches one row up and down
        part = height[lo:hi]
        core = slice(y0 - lo, y1 - lo)
        shade = cv2.Sobel(part, cv2.CV_32F, 1, 0, ksize=3, scale=0.035 * sun[0])[core]
        shade += cv2.Sobel(part, cv2.CV_32F, 0, 1, ksize=3, scale=0.035 * sun[1])[core]
        shade += f32(1.0)
        shade *= albedo[y0:y1]
        shade *= illum_w[y0:y1]
        soil_b8[y0:y1] = cv2.convertScaleAbs(shade, alpha=128.0)
    del height, albedo, illum_w, part, shade

    # full resolution: the illumination now (its float32 interpolation is the largest raster of all,
    # 384 MB by default: while little else is alive), the brightness with the grain after the plants
    illum8 = cv2.convertScaleAbs(_upsample(illum, (h, w)), alpha=128.0)
    grain_seed = int(rng.integers(0, 2**31 - 1))

    # soil colour: moist dark brown vs dry light grey-tan, at low resolution
    dry = np.array([150, 135, 106], np.float32)
    wet = np.array([112, 94, 72], np.float32)
    col_lo = dry[None, None, :] + (wet - dry)[None, None, :] * moist[:, :, None]
    col_lo += 6.0 * _grid_noise(rng, (lh, lw), 3.0)[:, :, None] * np.array([1.0, 0.6, 0.2], np.float32)
    return _SoilLight(np.clip(col_lo, 0, 255).astype(np.uint8), soil_b8, illum8, grain_seed)


class _SoilLight:
    """The soil and light layer: soil colour at low resolution, soil brightness at work resolution,
    illumination at full resolution (uint8, 128 = 1.0); brightness() finishes it at full resolution."""

    def __init__(self, colour_lo: np.ndarray, soil_b8: np.ndarray, illum8: np.ndarray, grain_seed: int) -> None:
        self.colour_lo, self.soil_b8, self.illum8, self.grain_seed = colour_lo, soil_b8, illum8, grain_seed

    def brightness(self) -> tuple[np.ndarray, np.ndarray]:
        """(soil, plant) brightness at full resolution, with per-pixel grain; uses up the rasters."""
        illum8, soil_b8, self.illum8, self.soil_b8 = self.illum8, self.soil_b8, None, None
        h, w = illum8.shape
        grain = np.empty((h, w), np.uint8)
        cv2.setRNGSeed(self.grain_seed)
        cv2.randu(grain, 90, 167)  # uniform, std ~22 levels
        _filter_in_place(grain, lambda x: cv2.GaussianBlur(x, (5, 5), 0.9), 2)  # ~1-2 px crumbs, std ~8 levels
        veg_full = cv2.addWeighted(illum8, 1.0, grain, 1.4, -1.4 * 128, dst=illum8)
        del illum8
        # unsharp mask: the relief was built at ~1 cm/px; crisp clod and crack edges at full res
        soil_full = _upsample(soil_b8, (h, w))
        del soil_b8

        def sharpen_and_grain(soil: np.ndarray, blurred: np.ndarray, y0: int, y1: int) -> np.ndarray:
            return cv2.addWeighted(cv2.addWeighted(soil, 1.8, blurred, -0.8, 0.0), 1.0, grain[y0:y1], 1.5, -1.5 * 128)

        _filter_in_place(soil_full, lambda x: cv2.GaussianBlur(x, (0, 0), 1.2), _GAUSS_REACH_1_2, sharpen_and_grain)
        return soil_full, veg_full


# vertical reach (rows) of cv2.GaussianBlur(uint8, (0, 0), 1.2): its kernel is round(1.2 * 6 + 1) | 1 = 9 taps;
# a reach of more rows than the kernel's gives the same pixels
_GAUSS_REACH_1_2 = 6


def _lines_f(slits: np.ndarray, tracks: np.ndarray, tread: np.ndarray, y0: int, y1: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """slits_f, tracks_f, tread_f of rows y0..y1 (float32, the blurred lines / 255 or x 0.3 / 255)."""
    sf, tf, rf = (x[y0:y1].astype(np.float32) for x in (slits, tracks, tread))
    sf *= np.float32(1.0 / 255.0)
    tf *= np.float32(1.0 / 255.0)
    rf *= np.float32(0.3 / 255.0)
    return sf, tf, rf


def _headland_soil(layout: _Layout, cfg: FieldConfig, slits: np.ndarray, tracks: np.ndarray, f: int, gsd: float) -> None:
    """No drill slits on the headlands and alleys; wheel tracks along the headlands (work raster, f px per work px)."""
    hh, ww = slits.shape
    u = (np.arange(ww) + 0.5) * f
    bare = layout.headland(u) | layout.alley(u)
    slits[:, bare] = 0
    th = max(1, int(round(cfg.track_width_m / gsd / f)))
    gauge = cfg.track_gauge_m / gsd
    for lo, hi in ((0.0, layout.west_px), (layout.east_px, ww * f)):
        lo, hi = max(lo, 0.0), min(hi, ww * f)
        if hi - lo < gauge + cfg.track_width_m / gsd:
            continue
        mid = 0.5 * (lo + hi)
        for x in (mid - 0.5 * gauge, mid + 0.5 * gauge):
            xi = int(round(x / f))
            cv2.line(tracks, (xi, 0), (xi, hh - 1), 255, th, cv2.LINE_8)


def _draw_cracks(rng: np.random.Generator, shape: tuple[int, int], cell_px: float) -> tuple[_Noise, _Noise]:
    """The two noises of a crack web: a smooth one of cell_px and a finer one (3.5x) that makes it wiggle."""
    return _Noise(rng, shape, cell_px), _Noise(rng, shape, cell_px / 3.5)


def _crack_index(noises: tuple[_Noise, _Noise], width: float) -> np.ndarray:
    """Ridged noise, quantised: |n| over [0, 3 width] as uint8, n = the smooth noise + 0.3 x the fine one.

    The crack value is exp(-(n / width)^2) (_crack_lut()[index]), bright along the zero set of n:
    the zero set of a smooth random field is a web of closed curves, like drying cracks.
    """
    n = noises[0].get()
    fine = noises[1].get()
    for y0, y1 in _strips(n.shape[0], n.shape[1] * 4):
        n[y0:y1] += np.float32(0.3) * fine[y0:y1]
    del fine
    # |n| quantised to uint8 over [0, 3 width], then a lookup table: much cheaper than exp()
    return cv2.convertScaleAbs(n, alpha=255.0 / (3.0 * width))


def _crack_lut() -> np.ndarray:
    lut = np.exp(-np.square(np.arange(256) * (3.0 / 255.0))).astype(np.float32)
    lut[-1] = 0.0
    return lut.reshape(1, 256)


def _draw_stones(rng: np.random.Generator, cfg: FieldConfig, paint: np.ndarray, gsd: float) -> None:
    h, w = paint.shape
    n = int(rng.poisson(cfg.stones_m2 * w * h * gsd * gsd))
    u, v = rng.uniform(0, w, n), rng.uniform(0, h, n)
    size = np.exp(rng.normal(math.log(0.012), 0.5, n)) / gsd  # ~1.2 cm typical
    ratio = rng.uniform(0.5, 1.0, n)
    ang = rng.uniform(0, 180, n)
    shade = rng.integers(0, _STONE_N, n) + _STONE_LO
    for i in range(n):
        axes = (max(0, int(round(0.5 * size[i] * _ONE))), max(0, int(round(0.5 * size[i] * ratio[i] * _ONE))))
        cv2.ellipse(paint, (int(u[i] * _ONE), int(v[i] * _ONE)), axes, float(ang[i]), 0, 360, int(shade[i]), -1, cv2.LINE_8, _SHIFT)


def _crop_plants(
    rng: np.random.Generator, cfg: FieldConfig, rows: _Rows, h: int, w: int, gsd: float,
    layout: _Layout | None = None, stand: np.ndarray | None = None, stand_rng: np.random.Generator | None = None,
) -> dict[str, np.ndarray]:
    """Positions, radii and looks of all sugar-beet plants (pixels).

    With a layout, no plants on the headlands and alleys and a per-plot size offset; with a stand
    loss grid, plants are dropped with its probability (drawn from stand_rng, so that the
    crop stream stays that of the classic preset) and the survivors there are smaller.
    """
    vigor_grid = _fbm(rng, (max(4, int(h * gsd / 0.5)), max(4, int(w * gsd / 0.5))), [24.0, 8.0, 2.0], [1.0, 0.6, 0.3])
    sp = cfg.plant_spacing_m / gsd
    us, vs, ks = [], [], []
    for k in range(len(rows.offsets)):
        n = int((rows.a_max - rows.a_min) / sp * 1.3) + 4
        steps = sp * np.clip(1.0 + cfg.plant_spacing_jitter * rng.standard_normal(n), 0.35, 2.0)
        a = rows.a_min + rng.uniform(0, sp) + np.cumsum(steps)
        a = a[a < rows.a_max]
        # gaps in runs: a two-state Markov chain along the row
        p = cfg.gap_probability
        stay = 0.45
        start = p * (1 - stay) / max(1e-9, 1 - p)
        r = rng.random(len(a))
        missing = np.zeros(len(a), bool)
        state = False
        for i in range(len(a)):
            state = r[i] < (stay if state else start)
            missing[i] = state
        a = a[~missing]
        c = rows.across(np.full(len(a), k), a) + rng.normal(0, cfg.plant_lateral_jitter_m / gsd, len(a))
        u, v = rows.to_uv(a, c)
        keep = (u > -0.15 / gsd) & (u < w + 0.15 / gsd) & (v > -0.15 / gsd) & (v < h + 0.15 / gsd)
        us.append(u[keep])
        vs.append(v[keep])
        ks.append(np.full(int(keep.sum()), k))
    u = np.concatenate(us)
    v = np.concatenate(vs)
    extra = None
    if layout is not None or stand is not None:
        k = np.concatenate(ks)
        keep = np.ones(len(u), bool)
        if layout is not None:
            keep &= ~(layout.headland(u, k) | layout.alley(u))
        if stand is not None:
            loss = _sample(stand, np.clip(u, 0, w - 1), np.clip(v, 0, h - 1), (h, w))
            keep &= stand_rng.random(len(u)) >= loss
        u, v, k = u[keep], v[keep], k[keep]
        extra = np.zeros(len(u))
        if stand is not None:
            loss = _sample(stand, np.clip(u, 0, w - 1), np.clip(v, 0, h - 1), (h, w))
            extra -= cfg.stand_size_loss * loss / max(cfg.stand_loss_max, 1e-9)
        if layout is not None:
            gu, gv, g0 = layout.trend
            extra += gu * u + gv * v + g0
            if layout.has_plots:
                ia, ik = layout.plot_index(u, k)
                extra += layout.plot_vigor[ia, ik]
    n = len(u)
    vig = _sample(vigor_grid, np.clip(u, 0, w - 1), np.clip(v, 0, h - 1), (h, w))
    size = cfg.plant_size_mean + cfg.plant_size_vigor * vig + cfg.plant_size_sd * rng.standard_normal(n)
    if extra is not None:
        size = size + extra
    size_frac = np.clip(size, 0.03, 1.0)
    dmin, dmax = cfg.plant_diameter_m
    radius = 0.5 * (dmin + (dmax - dmin) * size_frac) / gsd
    n_leaves = np.clip(np.rint(4 + 9 * size_frac + rng.normal(0, 1.2, n)), 4, 14).astype(np.int64)
    return {
        "u": u, "v": v, "radius": radius, "n_leaves": n_leaves,
        "theta0": rng.uniform(0, 2 * math.pi, n),
        "shade": np.clip(0.45 + 0.08 * vig + 0.07 * rng.standard_normal(n), 0.2, 0.75),
        "size_frac": size_frac,
    }


def _draw_crops(rng: np.random.Generator, plants: dict[str, np.ndarray], paint: np.ndarray, sun: tuple[float, float], gsd: float) -> None:
    golden = math.radians(137.5)
    nl = plants["n_leaves"]
    for k in range(int(nl.max()) if len(nl) else 0):
        idx = np.flatnonzero(nl > k)
        if len(idx) == 0:
            break
        m = len(idx)
        frac = k / np.maximum(nl[idx] - 1, 1)  # 0 oldest outer leaf .. 1 youngest inner leaf
        R = plants["radius"][idx]
        ang = plants["theta0"][idx] + k * golden + rng.normal(0, 0.18, m)
        length_total = R * (1.0 - 0.45 * frac) * rng.uniform(0.82, 1.08, m)
        petiole = length_total * rng.uniform(0.18, 0.32, m) * (1.0 - 0.5 * frac)
        blade = np.maximum(length_total - petiole, 1.0)
        width = blade * rng.uniform(0.50, 0.72, m)
        widest = rng.uniform(0.45, 0.62, m)
        cu, cv = plants["u"][idx], plants["v"][idx]
        blades = _leaf_polygons(cu, cv, ang, petiole, blade, width, widest, rng=rng)
        base = plants["shade"][idx] + 0.16 * frac + rng.normal(0, 0.06, m)  # young leaves lighter
        # which half faces the sun: the left half's outward normal is (-sin, cos)
        facing = -np.sin(ang) * sun[0] + np.cos(ang) * sun[1]
        lit = np.clip(base + 0.10 * np.abs(facing), 0, 1)
        dark = np.clip(base - 0.10 * np.abs(facing), 0, 1)
        col_full = _crop_paint(np.where(facing >= 0, dark, lit))
        col_half = _crop_paint(np.where(facing >= 0, lit, dark))
        _draw_blades(paint, blades, col_full, col_half)
        # petiole and midrib: a lighter line from the centre to most of the blade
        tip = petiole + 0.8 * blade
        p0 = np.stack([cu, cv], axis=-1)
        p1 = np.stack([cu + tip * np.cos(ang), cv + tip * np.sin(ang)], axis=-1)
        rib = _crop_paint(np.clip(base + 0.22, 0, 1))
        big = np.flatnonzero(blade * gsd > 0.025)
        _draw_lines(paint, p0[big], p1[big], rib[big])


def _weed_density(rng: np.random.Generator, cfg: FieldConfig, h: int, w: int, gsd: float) -> np.ndarray:
    """Weeds per m^2 on a ~0.5 m grid: dense patches, sparse areas and weed-free areas."""
    gh, gw = max(4, int(math.ceil(h * gsd / 0.5))), max(4, int(math.ceil(w * gsd / 0.5)))
    z = _fbm(rng, (gh, gw), [10.0, 4.0, 1.6], [1.0, 0.55, 0.3])  # ~5 m, 2 m, 0.8 m
    z2 = _fbm(rng, (gh, gw), [22.0, 8.0], [1.0, 0.5])
    t = _normal_quantile(1.0 - cfg.weed_patch_fraction)
    patch = np.clip((z - t) / 0.9, 0.0, 1.0) ** 1.3
    t2 = _normal_quantile(1.0 - cfg.weed_sparse_fraction)
    sparse = (z2 > t2).astype(np.float32) * np.clip(0.4 + 0.6 * (z2 - t2), 0.0, 1.5)
    return (cfg.weed_patch_density_m2 * patch + cfg.weed_sparse_density_m2 * sparse).astype(np.float32)


def _weed_density_patchy(
    rng: np.random.Generator, cfg: FieldConfig, rows: _Rows, layout: _Layout, h: int, w: int, gsd: float
) -> np.ndarray:
    """Weeds per m^2 on a 0.25 m grid: aggregated weeds on a mostly weed-free field.

    An infestation field (fractal noise of range ~weed_range_m) is zero on weed_free_fraction
    of the area and grows above its threshold; sparse weeds follow it, and discrete patches
    (log-uniform radius and peak density, elongated along the rows, ragged) sit where it is high.
    Headlands carry their own weeds; plots scale the density by their weed control factor and
    alleys are kept nearly bare.
    """
    cell = 0.25
    gh, gw = max(4, int(math.ceil(h * gsd / cell))), max(4, int(math.ceil(w * gsd / cell)))
    rc = cfg.weed_range_m / cell
    z = _fbm(rng, (gh, gw), [rc, 0.4 * rc, 0.15 * rc], [1.0, 0.45, 0.25])
    t = float(np.quantile(z, cfg.weed_free_fraction))  # this field's quantile: the share holds on every seed
    inf = np.clip((z - t) / 0.8, 0.0, None)
    dens = cfg.weed_background_m2 + cfg.weed_sparse_density_m2 * inf ** 1.5
    # discrete patches, placed preferentially where the infestation is high
    n = int(rng.poisson(cfg.weed_patches_ha * h * w * gsd * gsd / 1e4))
    if n > 0:
        prob = (0.05 + inf).reshape(-1)
        cells = rng.choice(prob.size, size=n, p=prob / prob.sum())
        py = (cells // gw + rng.random(n)).astype(float)
        px = (cells % gw + rng.random(n)).astype(float)
        r_lo, r_hi = cfg.weed_patch_radius_m
        radius = np.exp(rng.uniform(math.log(r_lo), math.log(r_hi), n)) / cell
        p_lo, p_hi = cfg.weed_patch_peak_m2
        peak = np.exp(rng.uniform(math.log(p_lo), math.log(p_hi), n))
        aspect = rng.uniform(1.0, 2.2, n)  # stretched along the rows by cultivation
        ragged = _fbm(rng, (gh, gw), [6.0, 2.5], [1.0, 0.6])  # ragged patch edges (1.5 m, 0.6 m)
        ct, st = math.cos(rows.theta), math.sin(rows.theta)
        for i in range(n):
            ra, rcross = radius[i] * math.sqrt(aspect[i]), radius[i] / math.sqrt(aspect[i])
            ext = ra + 2
            y0, y1 = max(0, int(py[i] - ext)), min(gh, int(py[i] + ext) + 1)
            x0, x1 = max(0, int(px[i] - ext)), min(gw, int(px[i] + ext) + 1)
            if y0 >= y1 or x0 >= x1:
                continue
            yy, xx = np.mgrid[y0:y1, x0:x1].astype(float)
            dx, dy = xx + 0.5 - px[i], yy + 0.5 - py[i]
            da, dc = dx * ct + dy * st, -dx * st + dy * ct
            d2 = (da / ra) ** 2 + (dc / rcross) ** 2
            d2 = d2 * np.exp(-0.7 * ragged[y0:y1, x0:x1])
            dens[y0:y1, x0:x1] += peak[i] * np.clip(1.0 - d2, 0.0, 1.0) ** 1.5
    if cfg.weed_clumping > 0:  # weeds aggregate at every scale: clumps of 0.4-1 m inside patches and sparse areas
        clump = np.exp(cfg.weed_clumping * _fbm(rng, (gh, gw), [4.0, 1.6], [1.0, 0.7]))
        dens *= clump / clump.mean()
    gy, gx = np.mgrid[0:gh, 0:gw]
    u = (gx + 0.5) * (cell / gsd)
    v = (gy + 0.5) * (cell / gsd)
    head = layout.headland(u)
    if cfg.headland_weed_density_m2 > 0 and head.any():
        zh = _fbm(rng, (gh, gw), [8.0 / cell, 3.0 / cell], [1.0, 0.6])
        dens = np.where(head, dens + cfg.headland_weed_density_m2 * np.clip(0.55 + 0.45 * zh, 0.0, 2.0), dens)
    if layout.has_plots:
        a, c = rows.to_ac(u, v)
        ia, ik = layout.plot_index(u, rows.nearest_row(a, c))
        dens = np.where(head, dens, dens * layout.plot_weed[ia, ik])
        dens = np.where(layout.alley(u), 0.2 * dens, dens)
    if cfg.weed_mean_density_m2 > 0 and dens.mean() > 0:
        dens *= float(np.clip(cfg.weed_mean_density_m2 / dens.mean(), 0.5, 2.0))
    return dens.astype(np.float32)


def _normal_quantile(p: float) -> float:
    """Inverse standard normal CDF (Acklam's rational approximation; |error| < 1.2e-9)."""
    p = min(max(p, 1e-9), 1 - 1e-9)
    a = [-3.969683028665376e01, 2.209460984245205e02, -2.759285104469687e02, 1.383577518672690e02, -3.066479806614716e01, 2.506628277459239e00]
    b = [-5.447609879822406e01, 1.615858368580409e02, -1.556989798598866e02, 6.680131188771972e01, -1.328068155288572e01]
    c = [-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e00, -2.549732539343734e00, 4.374664141464968e00, 2.938163982698783e00]
    d = [7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00, 3.754408661907416e00]
    if p < 0.02425:
        q = math.sqrt(-2 * math.log(p))
        return (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) / ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1)
    if p > 1 - 0.02425:
        return -_normal_quantile(1 - p)
    q = p - 0.5
    r = q * q
    return (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q / (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1)


def _weeds(rng: np.random.Generator, cfg: FieldConfig, rows: _Rows, density: np.ndarray, h: int, w: int, gsd: float) -> dict[str, np.ndarray]:
    """Weed positions from a Thomas cluster process whose parent intensity follows `density`."""
    area = w * h * gsd * gsd
    kinds_p = np.asarray(cfg.weed_kind_weights, float)
    kinds_p = kinds_p / kinds_p.sum()
    mean_children = np.array([3.0, 3.0, 9.0, 2.5])
    sigma_m = np.array([0.12, 0.15, 0.06, 0.2])
    dmax = float(density.max())
    if dmax <= 0:
        return {k: np.zeros(0) for k in ("u", "v", "kind", "diameter", "shade", "theta0", "late")}
    mu = float((kinds_p * mean_children).sum())
    n_cand = int(rng.poisson(dmax / mu * area))
    pu, pv = rng.uniform(0, w, n_cand), rng.uniform(0, h, n_cand)
    accept = rng.random(n_cand) < _sample(density, pu, pv, (h, w)) / dmax
    pu, pv = pu[accept], pv[accept]
    kind = rng.choice(4, size=len(pu), p=kinds_p)
    n_child = rng.poisson(mean_children[kind]) + 1
    ci = np.repeat(np.arange(len(pu)), n_child)
    kind_c = kind[ci]
    sig = sigma_m[kind_c] / gsd
    u = pu[ci] + rng.normal(0, 1, len(ci)) * sig
    v = pv[ci] + rng.normal(0, 1, len(ci)) * sig
    # some weeds grow inside the crop rows
    in_row = rng.random(len(u)) < cfg.weed_in_row_fraction
    a, c = rows.to_ac(u[in_row], v[in_row])
    k = rows.nearest_row(a, c)
    c_new = rows.across(k, a) + rng.normal(0, 0.025 / gsd, len(a))
    u[in_row], v[in_row] = rows.to_uv(a, c_new)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    u, v, kind_c = u[inside], v[inside], kind_c[inside]
    n = len(u)
    dmin, dmax_m = cfg.weed_diameter_m
    lo = np.array([0.015, 0.025, dmin, 0.015])[kind_c]
    hi = np.array([dmax_m, dmax_m, 0.025, 0.06])[kind_c]
    diameter = (lo + (hi - lo) * rng.beta(1.8, 2.2, n)) / gsd
    return {
        "u": u, "v": v, "kind": kind_c, "diameter": diameter,
        "shade": np.clip(0.5 + 0.13 * rng.standard_normal(n), 0.1, 0.9),
        "theta0": rng.uniform(0, 2 * math.pi, n),
        "late": rng.random(n) < 0.35,  # drawn after (over) the crop
    }


def _draw_weeds(rng: np.random.Generator, weeds: dict[str, np.ndarray], sel: np.ndarray, paint: np.ndarray, sun: tuple[float, float]) -> None:
    u, v, kind, dia = weeds["u"][sel], weeds["v"][sel], weeds["kind"][sel], weeds["diameter"][sel]
    shade, th0 = weeds["shade"][sel], weeds["theta0"][sel]
    R = 0.5 * dia
    # leafy kinds: broad-leaf rosettes, seedlings (two cotyledons), dark dicots
    n_leaves = np.select(
        [kind == WEED_BROADLEAF, kind == WEED_SEEDLING, kind == WEED_DARK_DICOT],
        [rng.integers(3, 7, len(u)), np.full(len(u), 2), rng.integers(2, 5, len(u))],
        0,
    )
    for k in range(int(n_leaves.max()) if len(u) else 0):
        idx = np.flatnonzero(n_leaves > k)
        m = len(idx)
        kk = kind[idx]
        seed_l = kk == WEED_SEEDLING
        step = np.where(seed_l, math.pi, np.where(kk == WEED_DARK_DICOT, 2.3, math.radians(137.5)))
        ang = th0[idx] + k * step + rng.normal(0, 0.25, m)
        frac = k / np.maximum(n_leaves[idx] - 1, 1)
        length = R[idx] * np.where(seed_l, 1.0, 1.0 - 0.35 * frac) * rng.uniform(0.8, 1.1, m)
        start = length * np.where(seed_l, 0.1, np.where(kk == WEED_BROADLEAF, 0.2, 0.12))
        blade = np.maximum(length - start, 0.8)
        ratio = np.where(seed_l, rng.uniform(0.45, 0.6, m), np.where(kk == WEED_BROADLEAF, rng.uniform(0.6, 0.9, m), rng.uniform(0.3, 0.45, m)))
        widest = np.where(kk == WEED_BROADLEAF, rng.uniform(0.35, 0.5, m), rng.uniform(0.5, 0.65, m))
        blades = _leaf_polygons(u[idx], v[idx], ang, start, blade, blade * ratio, widest, n_side=5, rng=rng)
        base = shade[idx] + 0.12 * frac + rng.normal(0, 0.05, m)
        facing = -np.sin(ang) * sun[0] + np.cos(ang) * sun[1]
        lit = np.clip(base + 0.12 * np.abs(facing), 0, 1)
        dark = np.clip(base - 0.12 * np.abs(facing), 0, 1)
        col_full = _weed_paint(kk, np.where(facing >= 0, dark, lit))
        col_half = _weed_paint(kk, np.where(facing >= 0, lit, dark))
        _draw_blades(paint, blades, col_full, col_half)
    # grass: thin blades radiating from a point with a narrow spread
    g = np.flatnonzero(kind == WEED_GRASS)
    if len(g):
        n_bl = rng.integers(2, 6, len(g))
        gi = np.repeat(g, n_bl)
        ang = th0[gi] + rng.normal(0, 0.6, len(gi))
        length = dia[gi] * rng.uniform(0.5, 1.0, len(gi))
        p0 = np.stack([u[gi], v[gi]], axis=-1)
        p1 = p0 + np.stack([np.cos(ang), np.sin(ang)], axis=-1) * length[:, None]
        col = _weed_paint(np.full(len(gi), WEED_GRASS), np.clip(shade[gi] + rng.normal(0, 0.12, len(gi)), 0, 1))
        _draw_lines(paint, p0, p1, col, 1)


def _shade_soil(paint: np.ndarray, plant_lut: np.ndarray, soil_b: np.ndarray, sun: tuple[float, float], gsd: float) -> None:
    """Darken the soil brightness (in place) by the soft shadows the vegetation casts away from the sun."""
    veg = cv2.LUT(paint, plant_lut)
    d = 0.012 / gsd  # plants ~3 cm tall, a low sun: a shadow about 1-2 cm long
    shift = np.float32([[1, 0, -sun[0] * d], [0, 1, -sun[1] * d]])
    sh = cv2.warpAffine(veg, shift, (paint.shape[1], paint.shape[0]), flags=cv2.INTER_LINEAR, borderValue=0)
    del veg
    k = max(3, int(round(0.015 / gsd)) | 1)
    h = paint.shape[0]
    for y0, y1 in _strips(h, paint.shape[1], min_rows=k):
        lo, hi = max(0, y0 - k), min(h, y1 + k)
        shadow = cv2.blur(sh[lo:hi], (k, k))[y0 - lo : y1 - lo]  # 255 = full shadow
        # soil x (255 - 0.42 shadow) / 255
        cv2.multiply(soil_b[y0:y1], cv2.bitwise_not(cv2.convertScaleAbs(shadow, alpha=0.42)), dst=soil_b[y0:y1], scale=1.0 / 255.0)


def _compose(
    paint: np.ndarray, soil: _SoilLight, rgb_lut: np.ndarray, class_lut: np.ndarray, sun: tuple[float, float], gsd: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(labels, rgb) of the painted field; the label raster takes the place of `paint`, soil is used up.

    rgb = blur3x3(colour x brightness / 128), the colour the palette's where painted and the soil's
    elsewhere, the brightness the plants' on plants and the shaded soil's elsewhere (stones get the
    soil shading too).  Each full-resolution raster is freed as soon as it is used up.
    """
    plant_lut = np.where(class_lut == SOIL, 0, 255).astype(np.uint8)
    h, w = paint.shape
    bright, veg_b = soil.brightness()
    _shade_soil(paint, plant_lut, bright, sun, gsd)
    for y0, y1 in _strips(h, w):
        cv2.copyTo(veg_b[y0:y1], cv2.LUT(paint[y0:y1], plant_lut), bright[y0:y1])
    del veg_b
    rgb = _upsample(soil.colour_lo, (h, w))  # the soil colour, then the field's colours in place
    rgb_lut3 = np.ascontiguousarray(rgb_lut.reshape(1, 256, 3))
    for y0, y1 in _strips(h, 3 * w):
        p, colour = paint[y0:y1], rgb[y0:y1]
        cv2.copyTo(cv2.LUT(cv2.cvtColor(p, cv2.COLOR_GRAY2RGB), rgb_lut3), p, colour)  # painted pixels: the palette's
        cv2.multiply(colour, cv2.cvtColor(bright[y0:y1], cv2.COLOR_GRAY2RGB), dst=colour, scale=1.0 / 128.0)
        cv2.LUT(p, class_lut, dst=p)  # the labels, in place of the paint
    del bright, p, colour
    _filter_in_place(rgb, lambda x: cv2.GaussianBlur(x, (3, 3), 0.55), 1)
    return paint, rgb


# --------------------------------------------------------------------------------------------
# public API


def field_shape_px(width_m: float, height_m: float, gsd_m: float) -> tuple[int, int]:
    """(height_px, width_px) of a field of the given size; validates the arguments."""
    for name, value in (("width_m", width_m), ("height_m", height_m), ("gsd_m", gsd_m)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"procedural field: {name} must be a finite number > 0, got {value!r}")
    w, h = int(round(width_m / gsd_m)), int(round(height_m / gsd_m))
    if w < 16 or h < 16:
        raise ValueError(f"procedural field: {width_m} x {height_m} m at {gsd_m} m/px is only {w} x {h} px (need >= 16)")
    if w * h > MAX_PIXELS:
        raise ValueError(f"procedural field: {w} x {h} px exceeds the limit of {MAX_PIXELS} px")
    return h, w


def generate_field(
    seed: int, width_m: float = DEFAULT_WIDTH_M, height_m: float = DEFAULT_HEIGHT_M,
    gsd_m: float = DEFAULT_GSD_M, config: FieldConfig | str | None = None,
) -> Field:
    """Paint a sugar-beet field (pure: no cache, same arguments give the same pixels).

    config: a FieldConfig, a preset name (PRESETS) or None for the default preset (DEFAULT_PRESET).
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"procedural field: seed must be an integer >= 0, got {seed!r}")
    cfg = _config(config)
    h, w = field_shape_px(width_m, height_m, gsd_m)
    # streams 0-5 are generator v1's (the classic preset draws from nothing else); the
    # field-scale features draw from streams of their own, so adding them leaves those intact
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence([int(seed), GENERATOR_VERSION]).spawn(8)]
    r_rows, r_soil, r_stone, r_crop, r_weed, r_sun, r_layout, r_stand = streams
    sun = _sun(r_sun, cfg)
    rows = _make_rows(r_rows, cfg, w, h, gsd_m)
    structured = cfg.headland_m[1] > 0 or cfg.plot_length_m > 0 or cfg.weed_model != "classic"
    layout = _make_layout(r_layout, cfg, rows, h, w, gsd_m) if structured else None
    # the soil layer and the plants draw from streams of their own and write rasters of their
    # own: the soil is painted in a second thread while this one draws the plants (its raster
    # operations run without the GIL, the plants' polygons are a million small cv2 calls)
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="procedural-soil") as pool:
        soil_job = pool.submit(_soil_and_light, r_soil, cfg, rows, h, w, gsd_m, sun, layout)
        rgb_lut, class_lut = _palette()
        paint = np.zeros((h, w), np.uint8)
        _draw_stones(r_stone, cfg, paint, gsd_m)
        stand = _stand_loss(r_stand, cfg, h, w, gsd_m) if cfg.stand_loss_max > 0 else None
        plants = _crop_plants(r_crop, cfg, rows, h, w, gsd_m, layout, stand, r_stand)
        if cfg.weed_model == "classic":
            density = _weed_density(r_weed, cfg, h, w, gsd_m)
        else:
            density = _weed_density_patchy(r_weed, cfg, rows, layout, h, w, gsd_m)
        weeds = _weeds(r_weed, cfg, rows, density, h, w, gsd_m)
        late = weeds["late"].astype(bool)
        _draw_weeds(r_weed, weeds, ~late, paint, sun)
        _draw_crops(r_crop, plants, paint, sun, gsd_m)
        _draw_weeds(r_weed, weeds, late, paint, sun)
        del plants, weeds, density, stand
        soil = soil_job.result()

    labels, rgb = _compose(paint, soil, rgb_lut, class_lut, sun, gsd_m)
    del soil
    return Field(
        name=field_name(seed, width_m, height_m, gsd_m, cfg), rgb=rgb, labels=labels, gsd_m=float(gsd_m),
        classes=dict(CLASS_NAMES), source=_source_text(seed, cfg), license="generated by the project (MIT)",
    )


def field_name(seed: int, width_m: float, height_m: float, gsd_m: float, config: FieldConfig | str | None = None) -> str:
    """'synthetic:SEED[:WxH]:PRESET', the spec of the field; WxH when not 60x40 m, plus '@GSD' after it
    when the GSD is not the default 5 mm/px (which a spec cannot ask for)."""
    cfg = _config(config)
    name = f"synthetic:{int(seed)}"
    if (width_m, height_m, gsd_m) != (DEFAULT_WIDTH_M, DEFAULT_HEIGHT_M, DEFAULT_GSD_M):
        name += f":{width_m:g}x{height_m:g}"
        if gsd_m != DEFAULT_GSD_M:
            name += f"@{gsd_m:g}"
    return f"{name}:{cfg.preset}"


def _source_text(seed: int, cfg: FieldConfig) -> str:
    text = f"procedural sugar-beet field, sim/world/procedural.py v{GENERATOR_VERSION}, preset {cfg.preset}"
    base = PRESETS.get(cfg.preset)
    if base is None or base != cfg:
        ref = base if base is not None else FieldConfig()
        changed = [f"{k}={v!r}" for k, v in asdict(cfg).items() if getattr(ref, k) != v and k != "preset"]
        text += f" (modified: {', '.join(changed)})" if changed else " (modified)"
    return f"{text}, seed {int(seed)}"


def cache_key(seed: int, width_m: float, height_m: float, gsd_m: float, config: FieldConfig | str | None = None) -> str:
    """Stable key of a generated field: generator version + every parameter (the preset's knobs included)."""
    payload = {"v": GENERATOR_VERSION, "seed": int(seed), "w": float(width_m), "h": float(height_m), "gsd": float(gsd_m),
               "cfg": asdict(_config(config))}
    return f"procedural-v{GENERATOR_VERSION}-s{int(seed)}-{content_key(payload, 16)}"


def load_or_generate(
    seed: int, width_m: float = DEFAULT_WIDTH_M, height_m: float = DEFAULT_HEIGHT_M,
    gsd_m: float = DEFAULT_GSD_M, cache_dir: str | Path | None = None, config: FieldConfig | str | None = None,
) -> Field:
    """The generated field from the disk cache (uncompressed .npy), generating it on a miss.

    config: a FieldConfig, a preset name or None (the default preset)."""
    folder = core_cache_dir(cache_dir) / "fields" / cache_key(seed, width_m, height_m, gsd_m, config)
    meta_path = folder / "meta.json"
    if meta_path.is_file():
        try:
            rgb, labels, meta = read_rasters(folder)
            field = Field(name=meta["name"], rgb=rgb, labels=labels, gsd_m=float(meta["gsd_m"]),
                          classes={int(k): v for k, v in meta["classes"].items()}, source=meta["source"], license=meta["license"],
                          rgb_digest=meta.get("rgb_digest"))
            if "rgb_digest" not in meta:  # an entry from before digests were recorded: record it once
                write_json_atomic(meta_path, {**meta, "rgb_digest": field.digest})
            return field
        except (OSError, ValueError, KeyError) as exc:  # a damaged entry: regenerate over it
            print(f"procedural field cache entry {folder} unreadable ({exc}); regenerating")
    field = generate_field(seed, width_m, height_m, gsd_m, config)
    write_rasters(folder, field.rgb, field.labels, {
        "name": field.name, "gsd_m": field.gsd_m, "classes": {str(k): v for k, v in field.classes.items()},
        "source": field.source, "license": field.license, "generator_version": GENERATOR_VERSION,
        "rgb_digest": field.digest})
    return field


def class_fractions(labels: np.ndarray) -> dict[str, float]:
    """Share of soil / crop / weed pixels."""
    counts = np.bincount(labels.reshape(-1), minlength=256).astype(float)
    total = max(1.0, counts.sum())
    return {CLASS_NAMES[c]: counts[c] / total for c in (SOIL, CROP, WEED)}
