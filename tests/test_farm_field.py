"""The farm preset (sim.world.farm*, sim.world.tiles): specs, windows that agree at tile seams,
determinism, the boundary and no-data, the weed-free share parameter, overviews, plain Fields."""
from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from sim.core.classes import CROP, IGNORE, SOIL, WEED
from sim.world.farm import MAX_WHOLE_PIXELS, FarmField
from sim.world.farm_layout import (
    _FREE_GIVEN_CLUSTERS,
    _MEAN_CLUSTER,
    DEFAULT_FARM_SIZE_M,
    FOOTPRINT_3CM_M,
    FarmConfig,
    _footprint_cells,
    build_layout,
    farm_config,
    grid_centres,
    polygon_mask,
)
from sim.world.farm_render import CHUNK_PX, FarmRenderer, periodic_window
from sim.world.field_io import check_field_spec, is_farm_spec, resolve_farm_field, resolve_field
from sim.world.tiles import TileCache

# sha256 of rgb then labels of the whole synthetic:3:20x20:farm (generator v1); a change to the
# farm generator's pixels must bump FARM_VERSION (cache keys) and this digest
FARM_20M_DIGEST = "05abb7e3e565e9f78d685199da3d5c2113e0f5a5b8f45361525a0afe521e1262"


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> FarmField:
    """synthetic:3:20x20:farm in 1024 px tiles (2 x 2 tiles), painted once."""
    field = FarmField(3, 20, 20, cache_dir=tmp_path_factory.mktemp("farm"), tile_px=1024)
    field.generate(workers=1)
    return field


def _digest(rgb: np.ndarray, labels: np.ndarray) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(rgb).tobytes())
    h.update(np.ascontiguousarray(labels).tobytes())
    return h.hexdigest()


# -- specs


def test_farm_presets_parse() -> None:
    assert farm_config("farm").weed_free_share == pytest.approx(0.40)
    assert farm_config("farm-w60") == FarmConfig(preset="farm-w60", weed_free_share=0.60)
    assert farm_config("farm-w40").preset == "farm"  # the default, by its plain name
    assert farm_config("patchy") is None
    with pytest.raises(ValueError, match="0-90"):
        farm_config("farm-w95")
    assert is_farm_spec("synthetic:7:300x300:farm") and is_farm_spec("synthetic:7:farm-w0")
    assert not is_farm_spec("synthetic:7:60x40:patchy")


@pytest.mark.parametrize("spec, needle", [
    ("synthetic:1:10x30:farm", "20-500 m"),
    ("synthetic:1:600x100:farm", "20-500 m"),
    ("synthetic:1:400x300:farm", "10 ha"),
    ("synthetic:1:100x100:farm-w91", "0-90"),
    ("synthetic:1:100x100:farmy", "unknown preset"),
])
def test_bad_farm_specs(spec, needle) -> None:
    with pytest.raises(ValueError, match=needle):
        check_field_spec(spec)


def test_large_farm_resolves_tiled_without_painting(tmp_path) -> None:
    field = resolve_field("synthetic:7:300x300:farm", cache_dir=tmp_path)
    assert isinstance(field, FarmField)
    assert field.shape == (30000, 30000) and field.gsd_m == 0.01 and field.tile_grid == (8, 8)
    assert field.name == "synthetic:7:300x300:farm" and not field.is_generated
    with pytest.raises(AttributeError, match="tiled"):
        _ = field.rgb
    with pytest.raises(ValueError, match="400000000"):
        field.to_field()
    default = resolve_farm_field("synthetic:7:farm", cache_dir=tmp_path)
    assert (default.width_m, default.height_m) == DEFAULT_FARM_SIZE_M
    assert field.height_px * field.width_px > MAX_WHOLE_PIXELS


# -- windows, tiles, determinism


def test_window_across_tile_seams_equals_tiles_and_direct_paint(small) -> None:
    # rows 900..1150 and columns 950..1100 straddle both tile seams (1024)
    rgb, lab = small.pixels(900, 1150, 950, 1100)
    t00, t01, t10, t11 = (small.tile(i, j) for i, j in ((0, 0), (0, 1), (1, 0), (1, 1)))
    cut = np.block([[t00[1][900:, 950:], t01[1][900:, :76]], [t10[1][:126, 950:], t11[1][:126, :76]]])
    assert np.array_equal(lab, cut)
    assert np.array_equal(rgb[:124, :74], t00[0][900:, 950:])
    assert np.array_equal(rgb[124:, 74:], t11[0][:126, :76])
    direct = small.render_window(900, 1150, 950, 1100)  # painted on its own, no tile involved
    assert np.array_equal(direct[0], rgb) and np.array_equal(direct[1], lab)
    assert not small.tile(0, 0)[0].flags.writeable  # the cache is read-only


def test_pixels_are_pinned(small) -> None:
    rgb, lab = small.pixels(0, small.height_px, 0, small.width_px)
    assert _digest(rgb, lab) == FARM_20M_DIGEST


def test_any_window_is_the_same_whatever_was_painted_before(small) -> None:
    fresh = FarmRenderer(small.layout)
    a = fresh.window(1500, 1700, 300, 700)
    fresh.window(0, 400, 0, 400)
    b = fresh.window(1500, 1700, 300, 700)
    c = small.pixels(1500, 1700, 300, 700)
    assert all(np.array_equal(x, y) for x, y in zip(a, b)) and all(np.array_equal(x, y) for x, y in zip(a, c))


def test_chunk_seams_are_invisible(small) -> None:
    rgb, lab = small.pixels(0, small.height_px, 0, small.width_px)
    inside = lab != IGNORE
    g = rgb.astype(np.int32).sum(axis=2)

    def step(r):  # mean |difference| between rows r-1 and r where both have data
        ok = inside[r - 1] & inside[r]
        return np.abs(g[r] - g[r - 1])[ok].mean()

    seams = [step(k * CHUNK_PX) for k in (1, 2, 3)]
    others = [step(k * CHUNK_PX + d) for k in (1, 2, 3) for d in (-100, -37, 61, 150)]
    assert max(seams) < 1.3 * np.mean(others)


def test_periodic_window_wraps() -> None:
    tex = np.arange(25, dtype=np.float32).reshape(5, 5)
    win = periodic_window(tex, 3, -2, 4, 4)
    assert np.array_equal(win, np.tile(tex, (3, 3))[3:7, 3:7])


def test_tile_cache_checks(tmp_path, small) -> None:
    with pytest.raises(ValueError, match="power of two"):
        TileCache(tmp_path, (100, 100), tile_px=1000)
    cache = TileCache(tmp_path / "c", (300, 200), render=lambda r0, r1, c0, c1: (np.zeros((r1 - r0, c1 - c0, 3), np.uint8),
                                                                                   np.zeros((r1 - r0, c1 - c0), np.uint8)), tile_px=128)
    assert cache.grid == (3, 2) and cache.bounds(2, 1) == (256, 300, 128, 200)
    rgb, lab = cache.window(100, 290, 50, 190)
    assert rgb.shape == (190, 140, 3) and lab.shape == (190, 140) and not cache.missing()
    np.save(cache._path(0, 0, "lab"), np.zeros((5, 5), np.uint8))  # a damaged tile is refused, naming the cache
    with pytest.raises(OSError, match="delete the folder"):
        cache.tile(0, 0)
    with pytest.raises(ValueError, match="not inside"):
        cache.window(0, 301, 0, 10)


# -- the field


def test_boundary_no_data_and_classes(small) -> None:
    rgb, lab = small.pixels(0, small.height_px, 0, small.width_px)
    values = set(np.unique(lab).tolist())
    assert values <= {SOIL, CROP, WEED, IGNORE} and {SOIL, CROP, IGNORE} <= values
    outside = lab == IGNORE
    assert not rgb[outside].any()  # black where there is no data, as in WeedMap
    expected = ~polygon_mask(small.polygon_px, 0, small.height_px, 0, small.width_px)
    assert np.array_equal(outside, expected)
    share = outside.mean()
    assert 0.02 < share < 0.4
    # boundary_m is the same polygon in world metres (y north), and the data mask follows it
    b = small.boundary_m
    assert np.allclose(b[:, 0], small.polygon_px[:, 0] * 0.01)
    assert np.allclose(b[:, 1], 20.0 - small.polygon_px[:, 1] * 0.01)
    assert small.data_mask.cells.mean() == pytest.approx(1 - share, abs=0.02)
    crop = np.mean(lab[~outside] == CROP)
    assert 0.03 < crop < 0.15  # a young beet crop, as the patchy preset's


def test_rows_headlands_and_tramlines() -> None:
    lay = build_layout(11, 120, 80)
    spacing_m = lay.main.spacing * lay.gsd_m
    assert 0.45 <= spacing_m <= 0.50
    tram_m = lay.tram_rows * spacing_m
    assert 16.0 <= tram_m <= 25.0 and lay.tram_rows % lay.config.seeder_rows == 0
    assert 0.0 < lay.headland_px * lay.gsd_m <= 0.12 * 120 + 1e-6
    # main rows are not sown on the headlands; headland rows only there
    u, v = grid_centres((0, 0), lay.height_px, lay.width_px)
    d0 = lay.ends[0].distance(u, v)
    k = np.zeros(u.shape, int)
    main = lay.zone_ok(0, k, u, v)
    head = lay.zone_ok(1, k, u, v)
    assert not (main & head).any()
    assert (d0[head] <= lay.headland_px).all() and (d0[main] > lay.headland_px).all()


def test_weed_free_share_follows_the_parameter() -> None:
    """The layout's expected share of 3 cm/px footprints without weed tracks the preset's parameter."""
    shares, infested = [], []
    for w in (0, 40, 80):
        lay = build_layout(21, 100, 100, farm_config(f"farm-w{w}"))
        u, v = grid_centres(lay.grids["weeds"].shape)
        ids, kept = _footprint_cells(lay, u.reshape(-1), v.reshape(-1))
        dens = lay.grids["weeds"].reshape(-1)
        lam = np.bincount(ids[ids >= 0], dens[ids >= 0] * 0.32 ** 2 / _MEAN_CLUSTER, minlength=len(kept))[kept]
        # P(weed pixels < 1e-4 of the cell) given Poisson clusters, as the generator calibrates it
        free = sum(q * np.exp(-lam) * lam ** n / math.factorial(n) for n, q in enumerate(_FREE_GIVEN_CLUSTERS))
        shares.append(float(np.mean(free)))
        infested.append(float(np.mean(dens[lay.inside(u, v).reshape(-1)] > 0)))
    assert infested[0] > infested[1] > infested[2]
    assert shares == pytest.approx([0.0, 0.4, 0.8], abs=0.05)  # the share jumps where a patch disappears
    assert FOOTPRINT_3CM_M == (14.4, 10.8)


def test_weed_free_share_moves_the_painted_weeds(tmp_path) -> None:
    a = FarmField(5, 20, 20, farm_config("farm-w0"), cache_dir=tmp_path, tile_px=2048)
    b = FarmField(5, 20, 20, farm_config("farm-w90"), cache_dir=tmp_path, tile_px=2048)
    la = a.render_window(512, 1536, 512, 1536)[1]  # 4 chunks in the field's middle
    lb = b.render_window(512, 1536, 512, 1536)[1]
    assert np.mean(la == WEED) > 3 * np.mean(lb == WEED)
    assert a.key != b.key and a.name.endswith(":farm-w0") and b.name.endswith(":farm-w90")


def test_overview_without_painting_matches_the_tiles(small) -> None:
    rgb_t, sh_t = small.overview(0.16, source="tiles")
    rgb_m, sh_m = small.overview(0.16, source="model")
    assert rgb_t.shape == rgb_m.shape and sh_t.shape == sh_m.shape == rgb_t.shape[:2] + (4,)
    mean_t, mean_m = sh_t.reshape(-1, 4).mean(0), sh_m.reshape(-1, 4).mean(0)
    assert mean_m[3] == pytest.approx(mean_t[3], abs=0.01)  # no data
    assert mean_m[1] == pytest.approx(mean_t[1], rel=0.35)  # crop cover
    assert np.abs(rgb_t.astype(int) - rgb_m.astype(int)).mean() < 25
    coarse, _ = small.overview(0.5)
    assert coarse.shape == (40, 40, 3)


def test_small_farm_is_a_plain_field(small) -> None:
    field = small.to_field(workers=1)
    assert field.rgb.shape == (2000, 2000, 3) and field.name == small.name
    assert field.boundary_m is not None and np.allclose(field.boundary_m, small.boundary_m)
    rgb, lab = small.pixels(0, 2000, 0, 2000)
    assert np.array_equal(field.rgb, rgb) and np.array_equal(field.labels, lab)
    again = small.to_field(workers=1)  # from its cache entry
    assert again.digest == field.digest
