"""The default procedural field is as uneven as the real WeedMap sugar-beet fields at the scale of
one camera footprint (14.4 m x 10.8 m at 3 cm/px), measured with sim.world.footprint_stats.

WeedMap (four fields, /work/shared/fields): vegetation ratio sigma per footprint mean 0.05-0.12
with CV 0.25-0.66, weed fraction 1.2-6.1 % with CV 0.46-1.27, soil 89-95 % of labelled pixels.
The default preset must lie inside that range with a margin: sigma CV >= 0.3, weed CV >= 0.8,
weed mean 1-6 %, soil 88-95 %.  Seed 0 is the real default (synthetic:0, ~10 s to generate);
other seeds (slow) show that the calibration is not a lucky seed.
"""
from __future__ import annotations

import pytest

from sim.core.camera import CameraModel
from sim.world.footprint_stats import field_statistics
from sim.world.procedural import DEFAULT_HEIGHT_M, DEFAULT_WIDTH_M, generate_field


def _check(field) -> None:
    stats = field_statistics(field, CameraModel(), [3.0])
    lv = stats.level(3.0)
    assert lv.n_cells == 12  # 4 x 3 complete footprints on 60 m x 40 m
    soil = stats.class_fractions["soil"]
    report = (f"{field.name}: sigma {lv.sigma.mean:.3f} cv {lv.sigma.cv:.2f}, weed {100 * lv.weed.mean:.2f} % "
              f"cv {lv.weed.cv:.2f}, soil {100 * soil:.1f} %")
    assert lv.sigma.cv >= 0.3, report
    assert lv.weed.cv >= 0.8, report
    assert 0.01 <= lv.weed.mean <= 0.06, report
    assert 0.88 <= soil <= 0.95, report
    assert 0.04 <= lv.sigma.mean <= 0.12, report
    assert stats.weed_correlation.length_m is not None and stats.weed_correlation.length_m > 1.5, report


def test_default_field_is_uneven_like_weedmap() -> None:
    field = generate_field(0)  # synthetic:0, the embedded default (60 m x 40 m at 5 mm/px)
    assert field.name == "synthetic:0:patchy"
    assert (field.width_m, field.height_m) == (pytest.approx(DEFAULT_WIDTH_M), pytest.approx(DEFAULT_HEIGHT_M))
    _check(field)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 5, 101, 201, 301])
def test_calibration_holds_for_other_seeds(seed) -> None:
    _check(generate_field(seed))


@pytest.mark.slow
def test_classic_field_is_even() -> None:
    """The classic preset stays what it was: footprints much more alike (why the default changed)."""
    stats = field_statistics(generate_field(0, config="classic"), CameraModel(), [3.0])
    lv = stats.level(3.0)
    assert lv.sigma.cv < 0.25 and lv.weed.cv < 0.8
