"""Raster windows (sim.core.window): a world rectangle at a resolution, the same from a plain
Field's arrays and from a farm field's tiles."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from sim.core.classes import IGNORE
from sim.core.field import Field
from sim.core.geometry import Rect
from sim.core.window import centre_labels, snap_window, window_step
from sim.world.farm import FarmField


@pytest.fixture(scope="module")
def farm(tmp_path_factory) -> FarmField:
    """synthetic:4:30x30:farm in 1024 px tiles (3 x 3), painted once."""
    field = FarmField(4, 30, 30, cache_dir=tmp_path_factory.mktemp("farm"), tile_px=1024)
    field.generate(workers=1)
    return field


@pytest.fixture(scope="module")
def whole(farm) -> Field:
    return farm.to_field(workers=1)


def _random_field(h: int = 120, w: int = 200) -> Field:
    rng = np.random.default_rng(0)
    return Field("r", rng.integers(0, 256, (h, w, 3), dtype=np.uint8), rng.integers(0, 3, (h, w), dtype=np.uint8), 0.01)


def test_window_step_and_snap() -> None:
    assert window_step(0.04, 0.01) == 4
    with pytest.raises(ValueError, match="whole multiple"):
        window_step(0.015, 0.01)
    with pytest.raises(ValueError, match="gsd_m"):
        window_step(0.0, 0.01)
    # 1 m x 0.5 m at (0.105, 0.203) on a 100 px-high field of 1 cm/px, snapped to 4 px blocks
    r0, r1, c0, c1 = snap_window(Rect(0.105, 0.203, 1.105, 0.703), 100, 0.01, 4)
    assert (c0, c1) == (8, 112) and (r0, r1) == (28, 80)
    assert snap_window(Rect(0.0, 0.0, 0.4, 0.4), 100, 0.01, 4) == (60, 100, 0, 40)  # on the grid: unchanged


def test_field_window_is_the_crop_of_the_arrays() -> None:
    f = _random_field()
    win = f.window(Rect(0.3, 0.2, 1.1, 0.9))
    # rows: y 0.9 -> v 30, y 0.2 -> v 100; cols 30 .. 110
    assert (win.r0, win.c0, win.step) == (30, 30, 1)
    np.testing.assert_array_equal(win.rgb, f.rgb[30:100, 30:110])
    np.testing.assert_array_equal(win.labels, f.labels[30:100, 30:110])
    assert win.rect == Rect(0.3, 0.2, 1.1, 0.9)
    coarse = f.window(Rect(0.3, 0.2, 1.1, 0.9), 0.04)  # snapped to 4 px blocks: rows 28..100, cols 28..112
    assert (coarse.r0, coarse.c0, coarse.rgb.shape) == (28, 28, (18, 21, 3))
    np.testing.assert_array_equal(coarse.rgb, cv2.resize(f.rgb[28:100, 28:112], (21, 18), interpolation=cv2.INTER_AREA))
    np.testing.assert_array_equal(coarse.labels, f.labels[30:100:4, 30:112:4])
    # field pixel -> window pixel
    m = coarse.field_to_window_matrix()
    np.testing.assert_allclose(m @ [28.0, 28.0, 1.0], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(m @ [32.0, 40.0, 1.0], [1.0, 3.0, 1.0])


def test_window_outside_the_field_repeats_the_edge_and_ignores_labels() -> None:
    f = _random_field()
    win = f.window(Rect(-0.05, 1.1, 0.05, 1.3))  # 5 px west of the field, 10 px north of it
    assert win.rgb.shape == (20, 10, 3) and (win.r0, win.c0) == (-10, -5)
    np.testing.assert_array_equal(win.rgb[0, 0], f.rgb[0, 0])
    np.testing.assert_array_equal(win.rgb[15, 7], f.rgb[5, 2])
    np.testing.assert_array_equal(win.rgb[3, 7], f.rgb[0, 2])  # north of the field: the edge row
    assert (win.labels[:10] == IGNORE).all() and (win.labels[:, :5] == IGNORE).all()
    np.testing.assert_array_equal(win.labels[10:, 5:], f.labels[0:10, 0:5])
    far = f.window(Rect(5.0, 5.0, 5.1, 5.1))  # nowhere near: the nearest corner pixel, no labels
    assert (far.labels == IGNORE).all() and (far.rgb == f.rgb[0, -1]).all()


@pytest.mark.parametrize("gsd_m", [0.01, 0.04, 0.16])
def test_farm_window_equals_the_crop_of_the_whole_raster(farm, whole, gsd_m) -> None:
    """Across tile seams (1024 px tiles) and past the field's edge, the tiles give what the whole arrays give."""
    for rect in (Rect(9.5, 12.0, 11.7, 21.3), Rect(-0.3, 28.9, 2.0, 30.4), Rect(0.0, 0.0, 30.0, 30.0)):
        a, b = farm.window(rect, gsd_m), whole.window(rect, gsd_m)
        assert (a.r0, a.c0, a.step, a.rect) == (b.r0, b.c0, b.step, b.rect)
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.labels, b.labels)
    win = farm.window(Rect(9.5, 12.0, 11.7, 21.3), gsd_m)
    r0, c0, k = win.r0, win.c0, win.step
    h, w = win.labels.shape
    np.testing.assert_array_equal(win.labels, whole.labels[r0 + k // 2: r0 + k * h: k, c0 + k // 2: c0 + k * w: k])
    _rgb, lab = farm.pixels(900, 1100, 1000, 1050)  # field pixels, the same rasters
    np.testing.assert_array_equal(lab, whole.labels[900:1100, 1000:1050])


@pytest.mark.parametrize("step", [1, 3, 4, 7])
def test_centre_labels_from_tiles_equal_the_whole_raster(farm, whole, step) -> None:
    """The map's ground truth (each cell's centre pixel), tile by tile, is the whole raster's (1024 px tiles: cells straddle seams)."""
    from perception.field_map import FieldMap

    got = centre_labels(farm, step)
    np.testing.assert_array_equal(got, centre_labels(whole, step))
    fmap = FieldMap(whole.height_px, whole.width_px, step)
    np.testing.assert_array_equal(got, fmap.ground_truth(whole.labels))
    with pytest.raises(ValueError, match="step"):
        centre_labels(whole, 0)


@pytest.mark.parametrize("step", [2, 3, 4, 8])
def test_block_mean_rounds_as_opencv_area_resize(step):
    from sim.core.window import block_mean

    img = np.random.default_rng(step).integers(0, 256, (8 * step, 6 * step, 3), dtype=np.uint8)
    want = cv2.resize(img, (6, 8), interpolation=cv2.INTER_AREA)
    assert np.array_equal(block_mean(img, step), want)
