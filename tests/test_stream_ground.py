"""The streamed ground (sim.world.stream_ground): windows under the footprint, the same images and
labels as the whole-field tiles, bounded textures, and a render client reopened under its budget."""
from __future__ import annotations

import numpy as np
import pybullet as p
import pytest
from worlds import make_world

from sim.core.camera import CameraModel, ground_footprint_polygon
from sim.core.field import Field
from sim.core.pose import Pose
from sim.world.farm import FarmField
from sim.world.ground import TextureVariant, make_level_image, padded_tile_pixels, texture_layout, tile_grid
from sim.world.procedural import generate_field
from sim.world.render import warp_labels
from sim.world.stream_ground import (
    CHUNK_TEXELS,
    MARGIN_TEXELS,
    StreamedGround,
    WindowKey,
    footprint_window,
    overview_image,
    texel_count,
    window_texture,
)
from sim.world.world import World, stream_by_default

SMALL_CAM = CameraModel(image_width_px=160, image_height_px=120)
POSES = [(3.1, 2.9, 0.4), (4.6, 3.2, -2.2), (4.0, 2.6, 1.3)]


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("uavsim-cache")


@pytest.fixture(scope="module")
def beet_field() -> Field:
    """8 m x 6 m at 5 mm/px: one tile of sim.world.ground."""
    return generate_field(5, width_m=8.0, height_m=6.0, config="classic")


def test_footprint_window_covers_the_footprint_on_the_block_grid() -> None:
    fp = np.array([[1.03, 2.2], [2.71, 2.45], [2.5, 3.9], [0.9, 3.6]])
    for level in (0, 2, 3):
        r0, r1, c0, c1 = footprint_window(fp, level, 0.01, 1000)
        block = CHUNK_TEXELS * 2**level
        assert r0 % block == 0 and r1 % block == 0 and c0 % block == 0 and c1 % block == 0
        m = MARGIN_TEXELS * 2**level  # field px of margin
        assert c0 <= 90 - m and c1 >= 271 + m and r0 <= 1000 - 390 - m and r1 >= 1000 - 220 + m
    with pytest.raises(ValueError, match="footprint"):
        footprint_window(np.zeros((4, 3)), 0, 0.01, 100)


def test_texture_size_does_not_depend_on_the_field(tmp_path) -> None:
    """The window of a view depends on the camera and its GSD, not on the field: the same on a
    30 m and a 300 m farm field (nothing painted), and within texel_count's bound at any yaw."""
    cam = CameraModel()
    bound = texel_count((cam.image_width_px, cam.image_height_px), 0.03, 0.01, 12, upsample=4)
    assert bound <= 2048**2  # 12.6 MB of RGB for TinyRenderer's 4x textures at 3 cm/px over 1 cm texels
    sizes = {}
    for side in (30, 300):
        farm = FarmField(4, side, side, cache_dir=tmp_path, tile_px=1024)
        ground = StreamedGround(farm, "tiny", tmp_path)
        try:
            for yaw in (0.0, 0.4, 0.8):
                pose = Pose(10.16, 12.08, cam.altitude_for_gsd(0.03), yaw)
                key = ground.key_for(0.03, ground_footprint_polygon(cam, pose))
                assert (key.variant.level, key.variant.upsample) == (2, 4)
                sizes.setdefault(yaw, set()).add((key.r1 - key.r0, key.c1 - key.c0))
                assert ((key.r1 - key.r0) // 4 * 4) * ((key.c1 - key.c0) // 4 * 4) <= bound
        finally:
            ground.close()
        assert side == 30 or len(farm.tiles.missing()) == len(farm.tiles.tiles())  # the 300 m field: nothing painted
    for got in sizes.values():  # the same up to one block of snapping (the grid starts at each field's north edge)
        rows, cols = zip(*got)
        assert max(rows) - min(rows) <= CHUNK_TEXELS * 4 and max(cols) - min(cols) <= CHUNK_TEXELS * 4, sizes


def test_window_texture_is_the_tiles_level_image(beet_field) -> None:
    """A streamed level image equals the crop of the tile's padded level image (sim.world.ground)."""
    field = beet_field
    tile = tile_grid(field.width_px, field.height_px)[0]
    lay = texture_layout(tile)
    padded = padded_tile_pixels(field.rgb, tile, lay)
    for level in (1, 2, 3):
        k = 2**level
        key = WindowKey(TextureVariant(level), 128, 128 + 512, -64, 64 + 768)  # past the west edge too
        got = window_texture(field, key)
        ref = make_level_image(padded, level)
        r, c = (key.r0 + lay.top) // k, (key.c0 + lay.left) // k
        np.testing.assert_array_equal(got, ref[r: r + (key.r1 - key.r0) // k, c: c + (key.c1 - key.c0) // k])


@pytest.mark.parametrize("renderer", ["tiny", "egl"])
def test_streamed_render_equals_the_tiles_render(renderer, cache, beet_field) -> None:
    """Same poses, same filter variants: the streamed images are the tiled ones (measured: mean
    absolute difference <= 0.001 grey levels, TinyRenderer and EGL), the labels identical."""
    field = beet_field
    for gsd in (0.005, 0.01, 0.024, 0.03) if renderer == "tiny" else (0.01, 0.024):
        imgs = {}
        for ground in ("tiles", "stream"):  # one EGL world at a time: two EGL plugins in one process disagree
            with make_world(field, renderer, cache, ground=ground) as w:
                imgs[ground] = [w.capture(SMALL_CAM, Pose(x, y, SMALL_CAM.altitude_for_gsd(gsd), yaw)) for x, y, yaw in POSES]
        for a, b in zip(imgs["tiles"], imgs["stream"]):
            np.testing.assert_array_equal(a.labels, b.labels)
            mask = a.labels != 255
            mad = np.abs(a.rgb.astype(float) - b.rgb.astype(float))[mask].mean()
            assert mad < 0.05, (renderer, gsd, mad)


def test_render_id_and_auto_ground(cache, beet_field) -> None:
    with World(beet_field, "tiny", cache, ground="stream") as w:
        assert w.streamed and w.render_id == "tiny:egl-filter-1:stream-1" and w.render_client != w.client
    with World(beet_field, "tiny", cache) as w:
        assert not w.streamed and w.render_client == w.client  # small fields keep their tiles by default
    assert not stream_by_default(beet_field)
    with pytest.raises(ValueError, match="ground"):
        World(beet_field, "tiny", cache, ground="quads")


def test_budget_reopens_the_render_client_and_images_stay(cache, beet_field) -> None:
    poses = [Pose(x, y, SMALL_CAM.altitude_for_gsd(0.01), yaw) for x, y, yaw in POSES * 2]
    with World(beet_field, "tiny", cache, ground="stream") as roomy:
        ref = [roomy.capture(SMALL_CAM, q).rgb for q in poses]
        assert roomy.ground.reopens == 0 and roomy.ground.loads == 3  # the repeated poses reuse their textures
    with World(beet_field, "tiny", cache, ground="stream", texture_budget_mb=0.5) as tight:
        got = [tight.capture(SMALL_CAM, q).rgb for q in poses]
        assert tight.ground.reopens >= 5 and tight.ground.held_mb <= 0.5 + 2.0  # one texture above the budget at most
    for a, b in zip(ref, got):
        np.testing.assert_array_equal(a, b)


def test_streamed_world_collides_at_z0_and_never_shows_the_vehicle(cache, beet_field) -> None:
    with World(beet_field, "tiny", cache, ground="stream") as w:
        for x, y in [(0.01, 0.01), (4.0, 3.0), (7.99, 5.99)]:
            hit = p.rayTest([x, y, 2.0], [x, y, -2.0], physicsClientId=w.client)[0]
            assert hit[0] >= 0 and hit[3][2] == pytest.approx(0.0, abs=1e-4)
        assert p.rayTest([8.5, 3.0, 2.0], [8.5, 3.0, -2.0], physicsClientId=w.client)[0][0] == -1
        pose = Pose(4.0, 3.0, 1.5, 0.0)
        bare = w.capture(SMALL_CAM, pose).rgb
        box = p.createMultiBody(0.0, -1, p.createVisualShape(p.GEOM_BOX, halfExtents=[0.2, 0.2, 0.05], rgbaColor=[1, 0, 0, 1],
                                                              physicsClientId=w.client), [4.0, 3.0, 0.5], physicsClientId=w.client)
        assert box >= 0 and (w.capture(SMALL_CAM, pose).rgb == bare).all()  # the flight client is not rendered


def test_tiled_farm_field_flies_streamed(tmp_path) -> None:
    """A farm field without whole arrays: streamed by default, labels as warped from the whole raster."""
    farm = FarmField(4, 30, 30, cache_dir=tmp_path, tile_px=1024)
    farm.generate(workers=1)
    whole = farm.to_field(workers=1)
    cam = CameraModel()
    with World(farm, "tiny", tmp_path) as w, World(whole, "tiny", tmp_path, ground="stream") as ref:
        assert w.streamed
        for x, y, yaw in [(10.2, 11.0, 0.3), (20.5, 6.0, -1.0), (2.0, 28.0, 2.0)]:  # the last past the field's edge
            pose = Pose(x, y, cam.altitude_for_gsd(0.03), yaw)
            cap, cref = w.capture(cam, pose), ref.capture(cam, pose)
            np.testing.assert_array_equal(cap.rgb, cref.rgb)
            np.testing.assert_array_equal(cap.labels, warp_labels(whole.labels, cap.image_to_field, cam.image_width_px,
                                                                  cam.image_height_px))


def test_overview_image_is_coarse_and_row_aligned(tmp_path) -> None:
    """The flight client's overview: every k-th pixel of a plain field, a farm field's own overview;
    widths a multiple of 4 (EGL's row alignment), the longest side within the limit."""
    rng = np.random.default_rng(2)
    f = Field("r", rng.integers(0, 256, (301, 460, 3), dtype=np.uint8), np.zeros((301, 460), np.uint8), 0.01)
    img = overview_image(f, max_px=100)  # k = 5: 60 x 92 samples, 92 already a multiple of 4
    np.testing.assert_array_equal(img, f.rgb[2::5, 2::5])
    g = Field("r", f.rgb[:, :450].copy(), np.zeros((301, 450), np.uint8), 0.01)
    assert overview_image(g, max_px=100).shape == (60, 92, 3)  # 90 samples wide, widened to 92
    farm = FarmField(4, 30, 30, cache_dir=tmp_path, tile_px=1024)  # nothing painted: from the layout
    img = overview_image(farm, max_px=256)
    assert max(img.shape[:2]) <= 256 + 3 and img.shape[1] % 4 == 0 and farm.tiles.missing() == farm.tiles.tiles()
