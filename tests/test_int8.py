"""The int8 trial's ship rule (pure) and a tiny quantisation of a random ERFNet."""
import math

import numpy as np
import pytest
import torch

from perception.erfnet import ERFNet
from perception.weights import DEFAULT_NORMALISATION
from sim.bench.int8 import interleaved_ms, pixel_agreement, verdict

GOOD = {"1.0": 0.80, "2.0": 0.70, "3.0": 0.60}


def test_verdict_ships_when_every_check_passes():
    ship, failures = verdict(1.3, 0.98, GOOD, {"1.0": 0.795, "2.0": 0.71, "3.0": 0.596})
    assert ship and failures == []


def test_verdict_rejects_too_slow():
    ship, failures = verdict(1.29, 0.999, GOOD, GOOD)
    assert not ship and len(failures) == 1 and "speed-up" in failures[0]


def test_verdict_rejects_low_agreement():
    ship, failures = verdict(2.0, 0.9799, GOOD, GOOD)
    assert not ship and "agreement" in failures[0]


def test_verdict_rejects_one_bin_dropping_more_than_the_margin():
    ship, failures = verdict(2.0, 0.99, GOOD, {"1.0": 0.80, "2.0": 0.70, "3.0": 0.594})
    assert not ship and failures == [failures[0]] and "3.0" in failures[0]


def test_verdict_rejects_missing_or_nan_bins():
    assert not verdict(2.0, 0.99, GOOD, {"1.0": 0.8, "2.0": 0.7})[0]
    assert not verdict(2.0, 0.99, GOOD, {**GOOD, "2.0": math.nan})[0]
    assert not verdict(math.nan, 0.99, GOOD, GOOD)[0]
    with pytest.raises(ValueError, match="miou_float"):
        verdict(2.0, 0.99, {}, {})


def test_pixel_agreement_counts_equal_labels():
    a = [np.zeros((2, 2), np.uint8), np.ones((1, 4), np.uint8)]
    b = [np.array([[0, 1], [0, 0]], np.uint8), np.ones((1, 4), np.uint8)]
    assert pixel_agreement(a, b) == pytest.approx(7 / 8)
    with pytest.raises(ValueError, match="same non-zero length"):
        pixel_agreement(a, b[:1])


def test_interleaved_ms_alternates_the_order():
    calls = []
    runs = {"a": lambda img: calls.append("a"), "b": lambda img: calls.append("b")}
    out = interleaved_ms(runs, [np.zeros(1)], 3)
    assert calls == ["a", "b", "b", "a", "a", "b"]
    assert {k: len(v) for k, v in out.items()} == {"a": 3, "b": 3}


def test_int8_random_erfnet_keeps_most_labels_of_fp32():
    from perception.quantise import Int8Segmenter, backend_available, core_input
    if not backend_available():
        pytest.skip("no x86 quantised engine / FX quantisation in this torch")
    torch.manual_seed(0)
    net = ERFNet().eval()
    rng = np.random.default_rng(0)
    calib = [rng.integers(0, 256, (24, 32, 3), dtype=np.uint8)]
    seg = Int8Segmenter(net, DEFAULT_NORMALISATION, calib)
    img = rng.integers(0, 256, (1, 20, 30, 3), dtype=np.uint8)  # padded to 24 x 32 inside
    labels = seg.segment_array(img)
    assert labels.shape == (1, 20, 30) and labels.dtype == np.uint8
    with torch.inference_mode():
        ref = net(core_input(img, DEFAULT_NORMALISATION))[:, :, :20, :30].argmax(1).numpy()
    assert (labels == ref).mean() > 0.7  # a random net's logits are close together; int8 still follows them
    assert seg.segment([img[0], img[0]])[1].shape == (20, 30)
    with pytest.raises(ValueError, match="calibration_images"):
        Int8Segmenter(net, DEFAULT_NORMALISATION, [])


def test_keep_float_names_must_be_modules():
    from perception.quantise import backend_available, quantise_core
    if not backend_available():
        pytest.skip("no x86 quantised engine / FX quantisation in this torch")
    with pytest.raises(ValueError, match="keep_float: not modules of ERFNet: 'decoder.nope'"):
        quantise_core(ERFNet(), [torch.zeros(1, 3, 8, 8)], keep_float=["decoder.nope"])


def test_unknown_backend_is_named():
    from perception.quantise import quantise_core
    with pytest.raises(ValueError, match="backend: expected one of x86, onednn, fbgemm, got 'qnnpack'"):
        quantise_core(ERFNet(), [torch.zeros(1, 3, 8, 8)], backend="qnnpack")
