"""The per-GSD validation curve in a weights file's metadata, and the levels it warns about."""
import json

from perception.validation_curve import level_checks, levels_that_do_not_pay, validation_curve
from sim.core.resources import asset_path

RISING = {"val_miou_per_gsd_bin": {"a": {"1.0": 0.80, "2.0": 0.70, "3.0": 0.60}}}


def test_a_curve_that_rises_towards_fine_gsd_warns_about_nothing():
    assert levels_that_do_not_pay(RISING, [1, 1.5, 2, 2.5, 3]) == []
    checks = level_checks(RISING, [1, 2, 3])
    assert [(c.gsd_cm, c.coarser_gsd_cm) for c in checks] == [(1.0, 2.0), (2.0, 3.0)]
    assert abs(checks[0].miou - 0.80) < 1e-12 and abs(checks[0].coarser_miou - 0.70) < 1e-12


def test_a_level_not_above_the_next_coarser_one_is_named():
    meta = {"val_miou_per_gsd_bin": {"a": {"1.0": 0.68, "1.5": 0.66, "2.0": 0.67, "3.0": 0.60}}}
    bad = levels_that_do_not_pay(meta, [1, 1.5, 2, 3])
    assert [c.gsd_cm for c in bad] == [1.5]
    assert "1.5 cm/px" in bad[0].describe() and "2 cm/px" in bad[0].describe()


def test_levels_compare_with_the_next_coarser_mission_level_not_the_next_bin():
    meta = {"val_miou_per_gsd_bin": {"a": {"1.0": 0.70, "1.5": 0.60, "2.0": 0.65}}}
    assert levels_that_do_not_pay(meta, [1, 2]) == []  # 0.70 > 0.65: the dip at 1.5 is not flown


def test_the_curve_averages_validation_fields_on_their_common_bins():
    meta = {"val_miou_per_gsd_bin": {"a": {"1.0": 0.8, "2.0": 0.6, "3.0": 0.5}, "b": {"1.0": 0.6, "2.0": 0.6}}}
    bins, miou = validation_curve(meta)
    assert list(bins) == [1.0, 2.0] and [round(v, 6) for v in miou] == [0.7, 0.6]


def test_no_curve_or_levels_outside_it_are_not_checked():
    assert validation_curve({}) is None and levels_that_do_not_pay({}, [1, 2, 3]) == []
    assert level_checks(RISING, [0.5, 4.0]) == []  # outside the bins the curve covers


def test_every_shipped_weights_file_carries_a_per_gsd_validation_curve():
    for name in ("erfnet_weights.json", "erfnet_cir_weights.json"):
        curve = validation_curve(json.loads(asset_path(name).read_text()))
        assert curve is not None and len(curve[0]) >= 5, name
