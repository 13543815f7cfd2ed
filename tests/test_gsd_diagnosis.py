"""Issue 24's diagnosis: flip counting on a common ground grid, confusion rows, per-GSD offsets."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from perception.training.gsd_bias import METADATA_KEY, GsdCalibratedSegmenter, bias_for_gsd, validate_gsd_bias
from perception.training.diagnose import (
    fine_to_coarse,
    flip_counts,
    flip_summary,
    pick_examples,
    resample_labels,
    row_normalised,
    scale_bar_px,
)
from sim.core.classes import IGNORE


def test_row_normalised_divides_by_the_whole_row_including_other_predictions():
    conf = np.array([[8, 2, 0, 0], [1, 6, 2, 1], [0, 0, 0, 0]])
    n = row_normalised(conf)
    assert n[0].tolist() == [0.8, 0.2, 0.0]
    assert n[1].tolist() == pytest.approx([0.1, 0.6, 0.2])  # the 'other' column keeps 0.1 of the row
    assert np.isnan(n[2]).all()
    with pytest.raises(ValueError, match="conf"):
        row_normalised(np.zeros((2, 3)))


def test_flip_counts_and_shares_by_direction():
    truth = np.array([[2, 2, 1, 0], [2, 1, 0, IGNORE]], np.uint8)
    coarse = np.array([[2, 1, 1, 0], [2, 2, 0, 0]], np.uint8)
    fine = np.array([[1, 2, 1, 0], [2, 2, 1, 0]], np.uint8)
    counts = flip_counts(truth, coarse, fine)
    assert counts.sum() == 7  # the IGNORE pixel is left out
    assert counts[2, 2, 1] == 1 and counts[2, 1, 2] == 1 and counts[0, 0, 1] == 1 and counts[1, 2, 2] == 1
    s = flip_summary(counts)
    assert s["pixels"] == 7
    assert s["flipped"] == pytest.approx(3 / 7)
    assert s["fixed"] == pytest.approx(1 / 7)  # weed: crop -> weed
    assert s["broken"] == pytest.approx(2 / 7)  # weed: weed -> crop, soil: soil -> crop
    weed_lost = next(d for d in s["directions"] if (d["truth"], d["coarse"], d["fine"]) == ("weed", "weed", "crop"))
    assert weed_lost["share"] == pytest.approx(1 / 7) and weed_lost["share_of_truth_class"] == pytest.approx(1 / 3)
    assert all(d["coarse"] != d["fine"] for d in s["directions"])
    assert pick_examples([counts, 2 * counts, np.zeros_like(counts)], 2, 2, 1, k=3) == [1, 0]
    with pytest.raises(ValueError, match="shapes"):
        flip_counts(truth, coarse[:, :3], fine)


def test_resample_puts_the_coarse_labels_on_the_fine_grid():
    # the same ground: a fine image at 1 cm/px inside a coarse one at 3 cm/px, offset by (6, 3) coarse pixels
    field_per_fine = np.diag([1.0, 1.0, 1.0])
    field_per_coarse = np.array([[3.0, 0, -18.0], [0, 3.0, -9.0], [0, 0, 1.0]])
    m = fine_to_coarse(field_per_fine, field_per_coarse)
    coarse = np.arange(12 * 16, dtype=np.uint8).reshape(12, 16)
    out = resample_labels(coarse, m, (6, 9))
    expected = coarse[(np.arange(6) + 9) // 3][:, (np.arange(9) + 18) // 3]
    assert np.array_equal(out, expected)
    outside = resample_labels(coarse, np.array([[1.0, 0, 100.0], [0, 1.0, 0], [0, 0, 1.0]]), (2, 2))
    assert (outside == IGNORE).all()


def test_scale_bar_is_round_and_in_pixels():
    assert scale_bar_px(0.01, 480) == (0.5, 50)
    assert scale_bar_px(0.03, 480) == (2.0, 67)
    with pytest.raises(ValueError):
        scale_bar_px(0.0, 480)


def test_gsd_bias_lookup_uses_the_own_bin_or_the_nearest_fitted_one():
    table = validate_gsd_bias({"values": {"1.0": [0, -0.2, 0.3], "2.0": [0, 0, -0.5], "3.0": [0, 0.1, 0]}}, 3, "meta")
    assert bias_for_gsd(table, 0.0102) == (1.0, (0.0, -0.2, 0.3))
    assert bias_for_gsd(table, 0.019) == (2.0, (0.0, 0.0, -0.5))
    assert bias_for_gsd(table, 0.035)[0] == 3.0  # beyond the fitted range: the nearest end
    assert bias_for_gsd(table, 0.005)[0] == 1.0
    with pytest.raises(ValueError, match="gsd_m"):
        bias_for_gsd(table, float("nan"))
    with pytest.raises(ValueError, match="3 finite offsets"):
        validate_gsd_bias({"values": {"1.0": [0, 1]}}, 3, "meta")
    with pytest.raises(ValueError, match="not a GSD"):
        validate_gsd_bias({"values": {"fine": [0, 0, 0]}}, 3, "meta")


def test_gsd_calibration_applies_the_offsets_of_the_capture_gsd(tmp_path):
    from perception.erfnet import ERFNet
    from perception.inference import Segmenter
    from perception.weights import save_weights

    torch.manual_seed(0)
    path = tmp_path / "w.pt"
    meta = {"input_normalisation": {"mean": [0.5] * 3, "std": [0.25] * 3},
            METADATA_KEY: {"values": {"1.0": [0.0, 0.0, 0.0], "3.0": [0.0, 0.0, 1000.0]}}}
    save_weights(ERFNet().eval(), path, meta)
    img = np.random.default_rng(0).integers(0, 256, (1, 24, 32, 3), dtype=np.uint8)
    plain = Segmenter(path, precision="fp32", jit=False, threads=1)
    cal = GsdCalibratedSegmenter(plain)
    assert np.array_equal(cal.segment(img, gsd_m=0.01), plain.segment(img))
    assert (cal.segment(img, gsd_m=0.03) == 2).all()
    assert isinstance(cal.segment(list(img), gsd_m=0.01), list) and cal.segment(img[0], gsd_m=0.01).shape == (24, 32)
    with pytest.raises(ValueError, match="gsd_m"):
        cal.segment(img)
    save_weights(ERFNet().eval(), tmp_path / "bare.pt", {"input_normalisation": meta["input_normalisation"]})
    with pytest.raises(ValueError, match=METADATA_KEY):
        GsdCalibratedSegmenter(Segmenter(tmp_path / "bare.pt", jit=False))


def test_per_gsd_fit_finds_each_bins_own_shift_and_only_on_training_fields():
    from perception.training.calibrate import fit_per_gsd_bias, training_sources

    rng = np.random.default_rng(0)
    logits, labels = {}, {}
    for b, shift in (("1.0", 1.5), ("3.0", 0.0)):
        y = rng.choice(3, size=4000, p=[0.8, 0.15, 0.05])
        x = rng.normal(0.0, 0.6, size=(4000, 3)).astype(np.float32)
        x[np.arange(4000), y] += 2.0
        x[:, 2] += shift
        logits[b], labels[b] = torch.from_numpy(x), torch.from_numpy(y)
    bias = fit_per_gsd_bias(logits, labels)
    # each bin gets its own correction: the weed offsets differ by the shift between the bins
    assert bias["1.0"][2] - bias["3.0"][2] == pytest.approx(-1.5, abs=0.3)
    assert bias["1.0"][0] == bias["3.0"][0] == 0.0
    cir = {"bands": ["nir", "red", "green"], "training_fields": ["weedmap-a", "weedmap-b-north80"]}
    assert [s.name for s in training_sources(cir)] == ["weedmap-a", "weedmap-b-north80"]
    with pytest.raises(ValueError, match="training_fields"):
        training_sources({**cir, "training_fields": ["weedmap-a"]})


def test_diagnose_scores_each_bin_and_flips_against_the_finest():
    from perception.training.diagnose import PairedShot, diagnose, format_markdown

    truth_fine = np.zeros((6, 9), np.uint8)
    truth_fine[:, 6:] = 2  # weed in the three right-hand columns
    coarse_h2f = np.array([[3.0, 0, -9.0], [0, 3.0, -6.0], [0, 0, 1.0]])  # fine grid = coarse pixels 3..5 x 2..3
    truth_coarse = np.zeros((6, 8), np.uint8)
    truth_coarse[:, 5:] = 2
    fine = PairedShot(0.01, np.zeros((6, 9, 3), np.uint8), truth_fine, np.eye(3))
    coarse = PairedShot(0.03, np.zeros((6, 8, 3), np.uint8), truth_coarse, coarse_h2f)
    pred_fine = truth_fine.copy()
    pred_coarse = truth_coarse.copy()
    pred_coarse[:, 5] = 1  # the coarse image calls the weed column under fine columns 6..8 crop
    res = diagnose("f", [{0.01: fine, 0.03: coarse}], [{0.01: pred_fine, 0.03: pred_coarse}])
    assert set(res["scores"]) == {"1.0", "3.0"}
    assert res["scores"]["1.0"]["miou"] == pytest.approx(1.0)
    assert res["scores"]["3.0"]["confusion_row_normalised"][2] == pytest.approx([0.0, 1 / 3, 2 / 3])
    f = res["flips"]["3->1"]
    assert f["pixels"] == 54 and f["flipped"] == pytest.approx(18 / 54) and f["fixed"] == pytest.approx(18 / 54)
    assert np.asarray(f["counts"])[2, 1, 2] == 18
    assert "| 3->1 | 33.33 % | 33.33 % | 0.00 % |" in format_markdown({"f": {"base": res}})


def test_comparison_table_gives_the_change_per_bin():
    from perception.training.diagnose import format_comparison

    def res(miou, weed):
        return {"scores": {"1.0": {"miou": miou, "iou": [0.9, 0.7, weed]}}, "flips": {}}

    table = format_comparison({"f": {"base": res(0.70, 0.50), "gsd-calibrated": res(0.72, 0.47)}, "g": {"base": res(0.6, 0.4)}})
    assert "| f | 1.0 | 0.700 | 0.720 | +0.020 | 0.500 | 0.470 | -0.030 |" in table
    assert "| g |" not in table  # scored one way only
