"""Ground world and rendering: geometry to the pixel, colours, label alignment, LOD, tiles, renderers."""
from __future__ import annotations

import math
import warnings
from pathlib import Path

import cv2
import numpy as np
import pybullet as p
import pytest
from worlds import make_world

import sim.world.render as render
from sim.core.camera import CameraModel
from sim.core.field import Field
from sim.core.io import array_digest
from sim.core.pose import Pose
from sim.core.resources import reference_fields_dir
from sim.flight.vehicle import DEFAULT_URDF_PATH
from sim.world.ground import (
    BLEND_STEPS,
    TextureCache,
    TextureVariant,
    egl_mip_blend,
    level_shape,
    lod_level,
    make_level_image,
    make_nearest_texture,
    max_level,
    nearest_variant,
    padded_tile_pixels,
    padded_width,
    texture_layout,
    tile_grid,
)
from sim.world.procedural import generate_field
from sim.world.render import to_cv2_inverse_map, world_to_image
from sim.world.world import World

SHARED_FIELD = reference_fields_dir() / "potato-north"
SMALL_CAM = CameraModel(image_width_px=160, image_height_px=120)  # focal 183.33 px
PALETTE = np.array([[120, 80, 50], [30, 170, 40], [230, 210, 20]], np.uint8)


def coded_field(h: int = 300, w: int = 400, gsd: float = 0.01) -> Field:
    """Each texel's colour encodes its own (col, row): R = col % 256, G = row % 256, B = high bits."""
    cc, rr = np.meshgrid(np.arange(w), np.arange(h))
    rgb = np.stack([cc % 256, rr % 256, (cc // 256) * 16 + rr // 256], -1).astype(np.uint8)
    return Field("coded", rgb, np.zeros((h, w), np.uint8), gsd)


def decode(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = rgb.astype(int)
    return c[..., 0] + 256 * (c[..., 2] // 16), c[..., 1] + 256 * (c[..., 2] % 16)


def pixel_centres_in_field(cap, camera: CameraModel) -> np.ndarray:
    uu, vv = np.meshgrid(np.arange(camera.image_width_px) + 0.5, np.arange(camera.image_height_px) + 0.5)
    return np.stack([uu, vv, np.ones_like(uu)], -1) @ cap.image_to_field.T


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("uavsim-cache")


# ---------------------------------------------------------------- pure ground helpers


def test_tile_grid_covers_raster_exactly():
    tiles = tile_grid(10, 7, 4)
    cover = np.zeros((7, 10), int)
    for t in tiles:
        cover[t.r0 : t.r1, t.c0 : t.c1] += 1
        assert t.width_px <= 4 and t.height_px <= 4
    assert (cover == 1).all()
    assert len(tiles) == 6 and len(tile_grid(12000, 8000)) == 6
    assert tiles[0].world_rect(7, 0.5) == (0.0, 1.5, 2.0, 3.5)  # row 0 is north
    with pytest.raises(ValueError, match="max_tile_px"):
        tile_grid(10, 10, 0)


def test_lod_level_rule():
    assert lod_level(0.01, 0.01, 10) == 0
    assert lod_level(0.03, 0.01, 10) == 2  # log2(3) = 1.58 -> nearest power of two is 4 texels
    assert lod_level(0.014, 0.01, 10) == 0
    assert lod_level(0.015, 0.01, 10) == 1
    assert lod_level(0.001, 0.01, 10) == 0  # finer than the field: full resolution
    assert lod_level(10.0, 0.01, 3) == 3  # clamped to the coarsest level
    with pytest.raises(ValueError, match="GSD"):
        lod_level(0.0, 0.01, 3)
    assert level_shape(4096, 3000, 2) == (1024, 750)
    assert level_shape(4096, 3000, 12) == (4, 1)  # widths stay a multiple of 4 (EGL row alignment)
    assert level_shape(320, 10, 4) == (20, 1) and level_shape(320, 10, 5) == (8, 1)
    assert padded_width(300) == 320 and padded_width(4096) == 4096
    assert level_shape(4224, 4224, 4) == (264, 264) and level_shape(4224, 4224, 6) == (64, 66)
    assert max_level(4096, 1000) == 12


def test_level_images_are_area_averages_and_cached(tmp_path):
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (100, 150, 3), dtype=np.uint8)
    field = Field("r", rgb, np.zeros((100, 150), np.uint8), 0.01)
    tile = tile_grid(150, 100, 64)[4]  # rows 64-100, cols 64-128: a 64 x 36 tile inside the field
    lay = texture_layout(tile)
    assert (lay.width, lay.height) == (192, 36 + 128)  # 64 + 64 + 64 rounded to a multiple of 64
    padded = padded_tile_pixels(rgb, tile, lay)
    # the tile itself sits at (top, left); around it the real neighbours, replicated past the field edge
    assert (padded[64:100, 64:128] == rgb[64:100, 64:128]).all()
    assert (padded[0:64, 0:64] == rgb[0:64, 0:64]).all()
    assert (padded[100:, 64:128] == rgb[-1:, 64:128]).all()  # south of the field: last row repeated
    assert (padded[64:100, 150:] == rgb[64:100, -1:]).all()  # east: neighbour up to the field edge, then repeated
    u0, v0, u1, v1 = lay.uv_rect()
    assert (u0 * lay.width, u1 * lay.width) == (64, 128) and (v0 * lay.height, v1 * lay.height) == (64, 100)
    assert (make_level_image(padded, 2) == cv2.resize(padded, (48, 41), interpolation=cv2.INTER_AREA)).all()
    tc = TextureCache(field, tmp_path, max_tile_px=64)
    path = tc.path(tile, 1)
    got = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
    assert got.shape == (82, 96, 3)
    assert (got == cv2.resize(padded, (96, 82), interpolation=cv2.INTER_AREA)).all()
    mtime = path.stat().st_mtime_ns
    assert TextureCache(field, tmp_path, max_tile_px=64).path(tile, 1).stat().st_mtime_ns == mtime  # reused
    other = rgb.copy()
    other[0, 0, 0] ^= 1
    assert array_digest(other) != array_digest(rgb)


# ---------------------------------------------------------------- renderer selection


def test_renderer_argument_checked(cache):
    field = coded_field(40, 60)
    with pytest.raises(ValueError, match="renderer"):
        World(field, "vulkan", cache)
    with pytest.raises(ValueError, match="Field"):
        World("not a field", "tiny", cache)


def test_egl_missing_raises_or_falls_back(cache, monkeypatch):
    field = coded_field(40, 60)
    monkeypatch.setattr(render, "egl_plugin_path", lambda: None)
    with pytest.raises(RuntimeError, match="EGL"):
        World(field, "egl", cache)
    with pytest.warns(RuntimeWarning, match="falling back to TinyRenderer"):
        with World(field, "auto", cache) as w:
            assert w.renderer == "tiny"
            assert w.capture(SMALL_CAM, Pose(0.3, 0.2, 1.0)).rgb.shape == (120, 160, 3)


def test_auto_prefers_egl_when_it_loads(cache):
    field = coded_field(40, 60)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with World(field, "auto", cache) as w:
            loaded = w.renderer
    if loaded == "tiny":
        assert any("falling back" in str(c.message) for c in caught)
    else:
        assert loaded == "egl" and not caught


# ---------------------------------------------------------------- geometry, colours, labels

RENDERERS = ["tiny", "egl"]


@pytest.mark.parametrize("renderer", RENDERERS)
def test_pixels_sample_the_texel_under_their_centre(renderer, cache):
    """A coordinate-coded texture tells which texel every pixel shows: the one under its centre."""
    field = coded_field()
    with make_world(field, renderer, cache, lod=False, max_tile_px=128) as w:  # 12 tiles of unequal size
        for z, yaw in [(1.0, 0.3), (0.8, 0.7), (1.3, -2.0)]:  # GSD <= field GSD: no minification
            cap = w.capture(SMALL_CAM, Pose(2.0, 1.5, z, yaw))
            col, row = decode(cap.rgb)
            pts = pixel_centres_in_field(cap, SMALL_CAM)
            hit = (col == np.floor(pts[..., 0])) & (row == np.floor(pts[..., 1]))
            # TinyRenderer samples nearest exactly; EGL filters bilinearly, which on this linear code
            # rounds to the same texel except where the code wraps (col 255 -> 256).  Tile edges
            # must not show: with unpadded textures EGL blended them with the opposite edge (~98 %).
            assert hit.mean() > (0.999 if renderer == "tiny" else 0.992), (z, yaw, hit.mean())


@pytest.mark.parametrize("renderer", RENDERERS)
def test_flat_ground_keeps_texture_colour(renderer, cache):
    rgb = np.empty((200, 300, 3), np.uint8)
    rgb[:] = (123, 201, 37)
    rgb[:, 150:] = (250, 12, 90)
    field = Field("flat", rgb, np.zeros((200, 300), np.uint8), 0.01)
    with make_world(field, renderer, cache) as w:
        for z in (SMALL_CAM.altitude_for_gsd(0.01), SMALL_CAM.altitude_for_gsd(0.03)):
            cap = w.capture(SMALL_CAM, Pose(0.8, 1.0, z, 0.4))
            inside = cv2.erode((cap.labels != 255).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
            left = pixel_centres_in_field(cap, SMALL_CAM)[..., 0] < 140
            diff = np.abs(cap.rgb.astype(int) - [123, 201, 37])[inside & left]
            assert diff.size and diff.max() <= 1, diff.max()


def _red_centroid(rgb: np.ndarray, around: tuple[float, float], radius: int = 12) -> tuple[float, float]:
    u0, v0 = int(around[0]), int(around[1])
    win = rgb[v0 - radius : v0 + radius + 1, u0 - radius : u0 + radius + 1].astype(float)
    weight = np.clip(win[..., 0] - win[..., 1], 0, None)
    weight[weight < 0.05 * weight.max()] = 0
    vv, uu = np.mgrid[v0 - radius : v0 + radius + 1, u0 - radius : u0 + radius + 1] + 0.5
    return float((uu * weight).sum() / weight.sum()), float((vv * weight).sum() / weight.sum())


@pytest.mark.parametrize("renderer", RENDERERS)
def test_marker_appears_at_its_projection(renderer, cache):
    rgb = np.full((300, 400, 3), 128, np.uint8)
    r0, c0 = 110, 240  # a 9 x 9 texel red square; its centre is field pixel (244.5, 114.5)
    rgb[r0 : r0 + 9, c0 : c0 + 9] = (255, 0, 0)
    field = Field("marker", rgb, np.zeros((300, 400), np.uint8), 0.01)
    mx, my = field.pixel_to_world(c0 + 4.5, r0 + 4.5)
    with make_world(field, renderer, cache) as w:
        for gsd, yaw, dx, dy in [(0.01, 0.0, -0.3, 0.2), (0.02, 0.9, 0.4, -0.3), (0.03, -2.4, -0.5, -0.4)]:
            pose = Pose(mx + dx, my + dy, SMALL_CAM.altitude_for_gsd(gsd), yaw)
            cap = w.capture(SMALL_CAM, pose)
            expected = world_to_image(SMALL_CAM, pose, mx, my)
            got = _red_centroid(cap.rgb, expected)
            assert math.dist(got, expected) < 1.0, (gsd, yaw, got, expected)


@pytest.mark.parametrize("renderer", RENDERERS)
def test_rgb_and_labels_line_up(renderer, cache):
    rng = np.random.default_rng(3)
    blocks = rng.integers(0, 3, (15, 20), dtype=np.uint8)
    labels = np.kron(blocks, np.ones((20, 20), np.uint8))
    labels[:, 197:203] = 2  # a thin stripe
    field = Field("classes", PALETTE[labels], labels, 0.01)
    with make_world(field, renderer, cache, max_tile_px=128) as w:
        for gsd, yaw in [(0.01, 0.5), (0.03, 0.0), (0.02, -1.2)]:
            pose = Pose(2.1, 1.4, SMALL_CAM.altitude_for_gsd(gsd), yaw)
            cap = w.capture(SMALL_CAM, pose)
            dist = np.linalg.norm(cap.rgb[:, :, None, :].astype(float) - PALETTE[None, None].astype(float), axis=-1)
            seen = dist.argmin(-1)
            lab = cap.labels
            ok_area = np.zeros_like(lab, dtype=bool)
            for k in range(3):  # pixels whose 5 x 5 neighbourhood is one class
                ok_area |= cv2.erode((lab == k).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
            assert ok_area.mean() > 0.15
            agree = (seen == lab)[ok_area].mean()
            assert agree > 0.995, (gsd, yaw, agree)


def test_own_vehicle_is_not_in_the_image(cache):
    """The camera sits at the body origin of the flight stage's quadrotor: its visuals must not show."""
    urdf = DEFAULT_URDF_PATH
    if not urdf.exists():
        pytest.skip(f"no vehicle model at {urdf}")
    field = coded_field(200, 300)
    with World(field, "tiny", cache) as w:
        pose = Pose(1.5, 1.0, 1.2, 0.3)
        bare = w.capture(SMALL_CAM, pose).rgb
        body = p.loadURDF(str(urdf), [pose.x, pose.y, pose.z], p.getQuaternionFromEuler([0, 0, pose.yaw]),
                          physicsClientId=w.client)
        assert body >= 0
        assert (w.capture(SMALL_CAM, pose).rgb == bare).all()
        # and the vehicle is visible to a camera farther away (so the check above could fail)
        seen = w.capture(SMALL_CAM, Pose(pose.x, pose.y, pose.z + 0.6, pose.yaw)).rgb
        assert (seen != w.capture(SMALL_CAM, Pose(pose.x, pose.y, pose.z + 0.6, pose.yaw)).rgb).sum() == 0
        p.removeBody(body, physicsClientId=w.client)
        assert (seen != w.capture(SMALL_CAM, Pose(pose.x, pose.y, pose.z + 0.6, pose.yaw)).rgb).any()


def test_capture_fields(cache):
    field = coded_field(60, 80)
    with World(field, "tiny", cache) as w:
        pose = Pose(0.4, 0.3, 1.0, 0.2)
        cap = w.capture(SMALL_CAM, pose, time_s=12.5)
        assert cap.rgb.shape == (120, 160, 3) and cap.rgb.dtype == np.uint8
        assert cap.labels.shape == (120, 160) and cap.labels.dtype == np.uint8
        assert cap.pose == pose and cap.time_s == 12.5
        assert cap.gsd_m == pytest.approx(SMALL_CAM.gsd(1.0))
        assert cap.image_to_field == pytest.approx(render.image_to_field_matrix(field, SMALL_CAM, pose))
        assert set(np.unique(cap.labels)) == {0, 255}  # field and outside
        with pytest.raises(ValueError, match="altitude"):
            w.capture(SMALL_CAM, Pose(0.4, 0.3, -1.0))
    with pytest.raises(RuntimeError, match="closed"):
        w.capture(SMALL_CAM, pose)


# ---------------------------------------------------------------- ground bodies


def test_ground_bodies_collide_at_z0_everywhere(cache):
    field = coded_field(200, 300)
    with World(field, "tiny", cache, max_tile_px=64) as w:
        assert len(w.ground.body_ids) == 20
        for body in w.ground.body_ids:
            (lo, hi) = p.getAABB(body, physicsClientId=w.client)
            assert hi[2] == pytest.approx(0.0, abs=0.02)  # AABB includes a small margin
        xs = [0.01, 0.64 - 1e-4, 1.28 + 1e-4, 2.99, 1.5]  # incl. points 0.1 mm from tile seams
        ys = [0.01, 0.72 + 1e-4, 1.36 - 1e-4, 1.99, 1.0]
        for x, y in zip(xs, ys):
            hit = p.rayTest([x, y, 2.0], [x, y, -2.0], physicsClientId=w.client)[0]
            assert hit[0] in w.ground.body_ids and hit[3][2] == pytest.approx(0.0, abs=1e-4)
        miss = p.rayTest([3.5, 1.0, 2.0], [3.5, 1.0, -2.0], physicsClientId=w.client)[0]
        assert miss[0] == -1  # outside the field


# ---------------------------------------------------------------- level of detail


def noise_field() -> Field:
    rng = np.random.default_rng(1)
    return Field("noise", rng.integers(0, 256, (600, 800, 3), dtype=np.uint8), np.zeros((600, 800), np.uint8), 0.005)


def _error_vs_area_reference(world: World, field: Field, gsd: float, yaw: float) -> float:
    pose = Pose(2.0, 1.5, SMALL_CAM.altitude_for_gsd(gsd), yaw)
    cap = world.capture(SMALL_CAM, pose)
    k = gsd / field.gsd_m
    small = cv2.resize(field.rgb, (round(field.width_px / k), round(field.height_px / k)), interpolation=cv2.INTER_AREA)
    to_small = np.diag([small.shape[1] / field.width_px, small.shape[0] / field.height_px, 1.0])
    ref = cv2.warpAffine(
        small,
        to_cv2_inverse_map(to_small @ cap.image_to_field),
        (SMALL_CAM.image_width_px, SMALL_CAM.image_height_px),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
    )
    inside = cap.labels != 255
    return float(np.abs(cap.rgb.astype(float) - ref)[inside].mean())


@pytest.mark.parametrize("renderer", RENDERERS)
def test_lod_render_matches_area_average(renderer, cache):
    """GSD 3 cm/px over a 0.5 cm/px noise field: LOD tracks the area average, nearest sampling aliases."""
    field = noise_field()
    with make_world(field, renderer, cache, lod=True) as w:
        err_lod = [_error_vs_area_reference(w, field, 0.03, yaw) for yaw in (0.0, 0.5)]
    with make_world(field, renderer, cache, lod=False) as w:
        err_full = [_error_vs_area_reference(w, field, 0.03, yaw) for yaw in (0.0, 0.5)]
    if renderer == "tiny":  # measured: ~5.4 (EGL's filter; ~7 with the plain levels) vs ~63 grey levels
        assert max(err_lod) < 0.25 * min(err_full), (err_lod, err_full)
    else:  # EGL mipmaps in hardware; LOD must not make it worse than that by much (~5.8 vs ~5.5)
        assert max(err_lod) < 1.25 * max(err_full) and max(err_lod) < 10, (err_lod, err_full)


def test_lod_binds_only_when_level_changes(cache):
    field = noise_field()
    with World(field, "tiny", cache, max_tile_px=256) as w:
        g = w.ground
        pose = Pose(2.0, 1.5, SMALL_CAM.altitude_for_gsd(0.02), 0.0)
        w.capture(SMALL_CAM, pose)
        assert g.binds > len(g.tiles)  # initial overview binds plus the new level
        before = g.binds
        w.capture(SMALL_CAM, Pose(2.05, 1.45, pose.z, 0.0))  # same tiles, same level
        assert g.binds == before  # nothing rebound
        w.capture(SMALL_CAM, Pose(2.0, 1.5, SMALL_CAM.altitude_for_gsd(0.01), 0.0))
        assert g.binds > before
        assert g.bind_for_view(0.01) > 0  # the tiles outside that footprint change level now
        assert g.bind_for_view(0.01) == 0
        levels = {t.bound_level for t in g.tiles if t.bound_level >= 0}
        assert 1 in levels  # 1 cm camera over 0.5 cm texels


def test_real_field_renders_plausibly(cache):
    """On the real potato field, a 1 cm/px capture resembles the area-averaged orthomosaic."""
    if not (SHARED_FIELD / "rgb.jpg").exists():
        pytest.skip(f"no shared field at {SHARED_FIELD}")
    bgr = cv2.imread(str(SHARED_FIELD / "rgb.jpg"))[:1200, :1600]
    labels = cv2.imread(str(SHARED_FIELD / "labels.png"), cv2.IMREAD_UNCHANGED)[:1200, :1600]
    field = Field("potato-crop", np.ascontiguousarray(bgr[:, :, ::-1]), np.ascontiguousarray(labels), 0.0028)
    with World(field, "tiny", cache) as w:
        err = _error_vs_area_reference(w, field, 0.01, 0.3)
    assert err < 12, err


# ---------------------------------------------------------------- TinyRenderer reproduces EGL's filtering


def test_egl_mip_blend_rule():
    """llvmpipe's trilinear weight (measured 0.107, 0.222, 0.281, 0.467 at ratio 1.1, 1.2, 1.25, 1.4)."""
    assert egl_mip_blend(0.5) == 0.0 and egl_mip_blend(1.0) == 0.0  # magnified: bilinear only
    assert egl_mip_blend(1.1) == pytest.approx(0.105)
    assert egl_mip_blend(1.2) == pytest.approx(0.22)
    assert egl_mip_blend(1.25) == pytest.approx(0.28125)
    assert egl_mip_blend(math.sqrt(2.0)) == pytest.approx(0.5)
    assert egl_mip_blend(2.0) == pytest.approx(1.0) and egl_mip_blend(10.0) == 1.0
    ratios = np.linspace(1.0, 2.0, 50)
    assert (np.diff([egl_mip_blend(r) for r in ratios]) > 0).all()
    with pytest.raises(ValueError, match="ratio"):
        egl_mip_blend(0.0)


def test_nearest_variant_rule():
    assert nearest_variant(0.01, 0.005, 10) == TextureVariant(1, 2, 0)  # never finer than the field's texels
    assert nearest_variant(0.02, 0.005, 10) == TextureVariant(2, 4, 0)
    assert nearest_variant(0.03, 0.005, 10) == TextureVariant(3, 4, 0)  # magnified 0.75: no blend
    assert nearest_variant(0.024, 0.005, 10) == TextureVariant(2, 4, 4)  # ratio 1.2: 0.22 * 16 = 3.52
    assert nearest_variant(0.01, 0.01, 10) == TextureVariant(0, 1, 0)  # camera at the field's GSD: plain level 0
    assert nearest_variant(10.0, 0.005, 3) == TextureVariant(3, 4, 0)  # clamped to the top level: no next level
    assert nearest_variant(0.02 * 1.004, 0.005, 10).plain is False
    # a loaded neighbour within one step is reused, so that altitude scatter does not alternate textures
    assert nearest_variant(0.024, 0.005, 10, [TextureVariant(2, 4, 3)]) == TextureVariant(2, 4, 3)
    assert nearest_variant(0.024, 0.005, 10, [TextureVariant(2, 4, 2), TextureVariant(1, 2, 4)]) == TextureVariant(2, 4, 4)


def test_nearest_textures_are_bilinear_upsamplings_and_cached(tmp_path):
    rng = np.random.default_rng(2)
    rgb = rng.integers(0, 256, (100, 150, 3), dtype=np.uint8)
    a = make_level_image(rgb, 1)
    b = make_level_image(rgb, 2)
    up = make_nearest_texture(a, None, TextureVariant(1, 4, 0))
    assert up.shape == (4 * a.shape[0], 4 * a.shape[1], 3)
    assert (up == cv2.resize(a, (4 * a.shape[1], 4 * a.shape[0]), interpolation=cv2.INTER_LINEAR)).all()
    blended = make_nearest_texture(a, b, TextureVariant(1, 2, 4)).astype(float)
    size = (2 * a.shape[1], 2 * a.shape[0])
    expect = 0.75 * cv2.resize(a, size, interpolation=cv2.INTER_LINEAR) + 0.25 * cv2.resize(b, size, interpolation=cv2.INTER_LINEAR)
    assert np.abs(blended - expect).max() <= 1.0
    with pytest.raises(ValueError, match="next level"):
        make_nearest_texture(a, None, TextureVariant(1, 2, 4))
    field = Field("r", rgb, np.zeros((100, 150), np.uint8), 0.01)
    tc = TextureCache(field, tmp_path, max_tile_px=64)
    tile = tile_grid(150, 100, 64)[4]
    assert tc.variant_path(tile, TextureVariant(1)) == tc.path(tile, 1)
    path = tc.variant_path(tile, TextureVariant(1, 2, 3))
    got = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
    lvl = [cv2.cvtColor(cv2.imread(str(tc.path(tile, k))), cv2.COLOR_BGR2RGB) for k in (1, 2)]
    assert (got == make_nearest_texture(lvl[0], lvl[1], TextureVariant(1, 2, 3))).all()
    assert f"of{BLEND_STEPS}" in path.name


def test_only_tiny_binds_nearest_textures(cache):
    field = coded_field(40, 60)
    with World(field, "tiny", cache) as w:
        assert w.ground.nearest_sampling and w.render_id == "tiny:egl-filter-1"
    with World(field, "tiny", cache, match_egl=False) as w:
        assert not w.ground.nearest_sampling and w.render_id == "tiny"
    with World(field, "tiny", cache, lod=False) as w:
        assert w.render_id == "tiny:full-resolution"  # no LOD: the renderer's own sampling of the full texture
    with make_world(field, "egl", cache) as w:
        assert not w.ground.nearest_sampling and w.render_id == "egl"


@pytest.fixture(scope="module")
def beet_field() -> Field:
    """A small procedural sugar-beet field: 8 m x 6 m at 5 mm/px, one tile."""
    return generate_field(5, width_m=8.0, height_m=6.0, config="classic")


PARITY_POSES = [(3.1, 2.9, 0.4), (4.6, 3.2, -2.2), (4.0, 2.6, 1.3)]


def _bilinear_level_image(field: Field, cap, camera: CameraModel, level: int, next_weight: float = 0.0) -> np.ndarray:
    """What EGL renders, computed with cv2: the tile's padded level image sampled bilinearly (and
    blended with the next level's by next_weight).  The field fits one tile."""
    tile = tile_grid(field.width_px, field.height_px)[0]
    lay = texture_layout(tile)
    padded = padded_tile_pixels(field.rgb, tile, lay)
    out = np.zeros((camera.image_height_px, camera.image_width_px, 3))
    for lvl, weight in ((level, 1.0 - next_weight), (level + 1, next_weight)):
        if weight == 0:
            continue
        img = make_level_image(padded, lvl)
        to_level = np.array([[img.shape[1] / lay.width, 0, 0], [0, img.shape[0] / lay.height, 0], [0, 0, 1.0]])
        to_padded = np.array([[1.0, 0, lay.left - tile.c0], [0, 1.0, lay.top - tile.r0], [0, 0, 1.0]])
        out += weight * cv2.warpAffine(img, to_cv2_inverse_map(to_level @ to_padded @ cap.image_to_field),
                                       (camera.image_width_px, camera.image_height_px),
                                       flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    return out


def _mad(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    return float(np.abs(a.astype(float) - b.astype(float))[mask].mean())


@pytest.mark.parametrize("gsd, bound", [(0.01, 2.2), (0.03, 1.0)])
def test_tiny_reproduces_egl_filter(gsd, bound, cache, beet_field):
    """TinyRenderer's image is EGL's bilinear filtering of the LOD level to 1-2 grey levels per pixel
    (measured 1.6-1.7 at 1 cm/px, where the nearest texture is capped at the field's own texels, and
    0.7 at 3 cm/px); binding the plain level, as before, differed by 3.1-3.7 (and the network lost
    0.01-0.08 image mIoU to EGL)."""
    field = beet_field
    level = lod_level(gsd, field.gsd_m, 12)
    with World(field, "tiny", cache) as tiny, World(field, "tiny", cache, match_egl=False) as plain:
        for x, y, yaw in PARITY_POSES:
            pose = Pose(x, y, SMALL_CAM.altitude_for_gsd(gsd), yaw)
            cap = tiny.capture(SMALL_CAM, pose)
            mask = cap.labels != 255
            emulated = _bilinear_level_image(field, cap, SMALL_CAM, level)
            new, old = _mad(cap.rgb, emulated, mask), _mad(plain.capture(SMALL_CAM, pose).rgb, emulated, mask)
            assert new < bound and new < 0.5 * old, (gsd, yaw, new, old)


@pytest.mark.parametrize("gsd, bound", [(0.01, 2.2), (0.03, 1.0)])
def test_tiny_matches_egl(gsd, bound, cache, beet_field):
    """The same poses with both renderers: EGL is the bilinear filter of the level, and TinyRenderer's
    image is within `bound` grey levels of EGL's (measured 1.6-1.7 and 0.7; before the fix 3.4-3.7 and 3.1-3.2)."""
    field = beet_field
    level = lod_level(gsd, field.gsd_m, 12)
    with make_world(field, "egl", cache) as egl, World(field, "tiny", cache) as tiny:
        for x, y, yaw in PARITY_POSES:
            pose = Pose(x, y, SMALL_CAM.altitude_for_gsd(gsd), yaw)
            e, t = egl.capture(SMALL_CAM, pose), tiny.capture(SMALL_CAM, pose)
            mask = e.labels != 255
            assert _mad(e.rgb, _bilinear_level_image(field, e, SMALL_CAM, level), mask) < 0.5  # EGL is that filter
            assert _mad(t.rgb, e.rgb, mask) < bound, (gsd, yaw)


def test_trilinear_weight_matches_egl(cache, beet_field):
    """At 2.4 cm/px over 5 mm texels EGL minifies level 2 (ratio 1.2) and blends towards its next mip
    level by egl_mip_blend; TinyRenderer's texture carries the same blend."""
    field = beet_field
    gsd = 0.024
    ratio = gsd / (field.gsd_m * 4)
    with make_world(field, "egl", cache) as egl, World(field, "tiny", cache) as tiny:
        for x, y, yaw in PARITY_POSES[:2]:
            pose = Pose(x, y, SMALL_CAM.altitude_for_gsd(gsd), yaw)
            e, t = egl.capture(SMALL_CAM, pose), tiny.capture(SMALL_CAM, pose)
            mask = e.labels != 255
            tri = _mad(e.rgb, _bilinear_level_image(field, e, SMALL_CAM, 2, egl_mip_blend(ratio)), mask)
            bil = _mad(e.rgb, _bilinear_level_image(field, e, SMALL_CAM, 2), mask)
            assert tri < 0.6 and tri < 0.6 * bil, (tri, bil)
            assert _mad(t.rgb, e.rgb, mask) < 1.2
            assert {tl.bound.blend_q for tl in tiny.ground.tiles} == {round(egl_mip_blend(ratio) * BLEND_STEPS)}
