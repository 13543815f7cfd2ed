"""Procedural sugar-beet field: determinism, class statistics, patchy weeds, cache round trip."""
from __future__ import annotations

import numpy as np
import pytest

from sim.core.classes import CROP, SOIL, WEED
from sim.world.procedural import (
    FieldConfig,
    cache_key,
    class_fractions,
    field_shape_px,
    generate_field,
    load_or_generate,
)


@pytest.fixture(scope="module")
def small() -> object:
    return generate_field(1, 4.0, 3.0)


@pytest.fixture(scope="module")
def weedy() -> object:
    # a bigger field so that both weed-free and dense areas appear; coarser GSD keeps it fast
    return generate_field(2, 24.0, 16.0, gsd_m=0.01)


def test_shape_and_types(small) -> None:
    assert small.rgb.shape == (600, 800, 3) and small.rgb.dtype == np.uint8
    assert small.labels.shape == (600, 800) and small.labels.dtype == np.uint8
    assert small.gsd_m == 0.005
    assert small.width_m == pytest.approx(4.0) and small.height_m == pytest.approx(3.0)


def test_deterministic_from_seed(small) -> None:
    again = generate_field(1, 4.0, 3.0)
    assert np.array_equal(again.rgb, small.rgb)
    assert np.array_equal(again.labels, small.labels)


def test_different_seeds_differ(small) -> None:
    other = generate_field(5, 4.0, 3.0)
    assert not np.array_equal(other.labels, small.labels)
    assert np.mean(other.rgb != small.rgb) > 0.5


def test_labels_only_soil_crop_weed(weedy) -> None:
    values = set(np.unique(weedy.labels).tolist())
    assert values <= {SOIL, CROP, WEED}
    assert {SOIL, CROP, WEED} <= values


def test_class_fractions_sane(weedy) -> None:
    f = class_fractions(weedy.labels)
    assert 0.03 <= f["crop"] <= 0.2
    assert 0.0005 <= f["weed"] <= 0.08
    assert f["soil"] > 0.7


def test_weeds_spatially_uneven(weedy) -> None:
    """Tiles of 2 m x 2 m: some without any weed, some dense ones (max >> median)."""
    lab = weedy.labels
    t = int(round(2.0 / weedy.gsd_m))
    tiles = [
        float(np.mean(lab[y : y + t, x : x + t] == WEED))
        for y in range(0, lab.shape[0] - t + 1, t)
        for x in range(0, lab.shape[1] - t + 1, t)
    ]
    tiles = np.array(tiles)
    assert np.mean(tiles == 0.0) >= 0.1, "expected weed-free tiles"
    assert tiles.max() >= 0.01, "expected a dense weed tile"
    assert tiles.max() >= 8 * max(np.median(tiles), 1e-4)


def test_crop_in_rows(weedy) -> None:
    """Crop pixels concentrate on lines ~0.5 m apart: the crop profile across rows is periodic."""
    crop = (weedy.labels == CROP).astype(float)
    profile = crop.mean(axis=1)  # rows run roughly east-west: average along x
    profile = profile - profile.mean()
    spectrum = np.abs(np.fft.rfft(profile))
    freqs = np.fft.rfftfreq(len(profile), d=weedy.gsd_m)  # cycles per metre
    peak = freqs[1 + np.argmax(spectrum[1:])]
    assert peak == pytest.approx(2.0, abs=0.25)


def test_vegetation_greener_than_soil(small) -> None:
    rgb = small.rgb.astype(float)
    excess_green = 2 * rgb[..., 1] - rgb[..., 0] - rgb[..., 2]
    assert excess_green[small.labels == CROP].mean() > excess_green[small.labels == SOIL].mean() + 20


def test_config_changes_the_field() -> None:
    sparse = generate_field(3, 4.0, 3.0, gsd_m=0.01, config=FieldConfig(plant_spacing_m=0.6))
    dense = generate_field(3, 4.0, 3.0, gsd_m=0.01, config=FieldConfig(plant_spacing_m=0.15))
    assert class_fractions(dense.labels)["crop"] > 1.5 * class_fractions(sparse.labels)["crop"]


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="width_m"):
        field_shape_px(-1.0, 3.0, 0.005)
    with pytest.raises(ValueError, match="gsd_m"):
        field_shape_px(4.0, 3.0, 0.0)
    with pytest.raises(ValueError, match="exceeds the limit"):
        field_shape_px(1000.0, 1000.0, 0.001)
    with pytest.raises(ValueError, match="seed"):
        generate_field(-3, 4.0, 3.0)


def test_cache_key_depends_on_parameters() -> None:
    k = cache_key(1, 4.0, 3.0, 0.005)
    assert k == cache_key(1, 4.0, 3.0, 0.005)
    assert k != cache_key(2, 4.0, 3.0, 0.005)
    assert k != cache_key(1, 4.0, 3.0, 0.01)
    assert k != cache_key(1, 4.0, 3.0, 0.005, FieldConfig(row_spacing_m=0.45))


def test_cache_round_trip(tmp_path, small, monkeypatch) -> None:
    first = load_or_generate(1, 4.0, 3.0, cache_dir=tmp_path)
    assert np.array_equal(first.rgb, small.rgb)
    entries = list((tmp_path / "fields").iterdir())
    assert len(entries) == 1 and (entries[0] / "rgb.npy").is_file() and (entries[0] / "labels.npy").is_file()

    # the second call must come from the cache, not from the generator
    import sim.world.procedural as pf

    def boom(*args, **kwargs):
        raise AssertionError("generator called on a cache hit")

    monkeypatch.setattr(pf, "generate_field", boom)
    second = load_or_generate(1, 4.0, 3.0, cache_dir=tmp_path)
    assert isinstance(second.rgb, np.ndarray) and not isinstance(second.rgb, np.memmap)
    assert np.array_equal(second.rgb, small.rgb) and np.array_equal(second.labels, small.labels)
    assert second.name == small.name and second.gsd_m == small.gsd_m


def test_cache_dir_from_environment(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("UAVSIM_CACHE", str(tmp_path / "envcache"))
    load_or_generate(4, 2.0, 2.0, gsd_m=0.01)
    assert any((tmp_path / "envcache" / "fields").iterdir())


def test_damaged_cache_entry_is_regenerated(tmp_path) -> None:
    field = load_or_generate(6, 2.0, 2.0, gsd_m=0.01, cache_dir=tmp_path)
    entry = next((tmp_path / "fields").iterdir())
    (entry / "rgb.npy").write_bytes(b"not a numpy file")
    again = load_or_generate(6, 2.0, 2.0, gsd_m=0.01, cache_dir=tmp_path)
    assert np.array_equal(again.rgb, field.rgb)
