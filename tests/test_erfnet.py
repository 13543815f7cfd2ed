"""ERFNet architecture and CPU inference (bf16 vs fp32 agreement)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from perception.erfnet import ERFNet, count_parameters, pad_amounts
from perception.inference import Segmenter, cpu_supports_bf16, normalise_batch, resolve_precision
from perception.weights import DEFAULT_WEIGHTS


def test_parameter_count_as_published():
    n = count_parameters(ERFNet())
    assert 2_000_000 <= n <= 2_100_000, n


@pytest.mark.parametrize("h,w", [(37, 53), (8, 8), (61, 45), (5, 3)])
def test_forward_returns_input_size(h, w):
    torch.manual_seed(0)
    net = ERFNet().eval()
    with torch.inference_mode():
        out = net(torch.randn(2, 3, h, w))
    assert out.shape == (2, 3, h, w)


def test_forward_rejects_wrong_channels():
    with pytest.raises(ValueError, match="N x 3 x H x W"):
        ERFNet()(torch.zeros(1, 4, 16, 16))


def test_pad_amounts():
    assert pad_amounts(360, 480) == (0, 0)
    assert pad_amounts(37, 53) == (3, 3)
    with pytest.raises(ValueError):
        pad_amounts(0, 5)


def test_normalise_batch_values():
    img = np.full((1, 2, 2, 3), 255, np.uint8)
    x = normalise_batch(img, [0.5, 0.5, 0.5], [0.25, 0.5, 1.0])
    assert x.shape == (1, 3, 2, 2)
    np.testing.assert_allclose(x[0, :, 0, 0].numpy(), [2.0, 1.0, 0.5], rtol=1e-6)


def _segmenters(jit: bool = False):
    if DEFAULT_WEIGHTS.is_file():
        return (Segmenter(DEFAULT_WEIGHTS, precision="bf16", jit=jit), Segmenter(DEFAULT_WEIGHTS, precision="fp32", jit=False))
    torch.manual_seed(0)
    net = ERFNet().eval()
    return Segmenter(model=net, precision="bf16", jit=jit), Segmenter(model=net, precision="fp32", jit=False)


def test_segmenter_batch_shapes_and_dtype():
    torch.manual_seed(0)
    seg = Segmenter(model=ERFNet().eval(), precision="fp32", jit=False)
    rng = np.random.default_rng(0)
    a = rng.integers(0, 256, (21, 30, 3), dtype=np.uint8)
    b = rng.integers(0, 256, (16, 24, 3), dtype=np.uint8)
    out = seg.segment([a, b, a])
    assert [o.shape for o in out] == [(21, 30), (16, 24), (21, 30)]
    assert all(o.dtype == np.uint8 and o.max() <= 2 for o in out)
    np.testing.assert_array_equal(out[0], out[2])
    arr = seg.segment(np.stack([a, a]))
    assert arr.shape == (2, 21, 30)
    np.testing.assert_array_equal(arr[0], out[0])
    assert seg.segment(a).shape == (21, 30)
    with pytest.raises(ValueError, match="uint8"):
        seg.segment([a.astype(np.float32)])


def test_jit_and_eager_agree():
    torch.manual_seed(1)
    net = ERFNet().eval()
    img = np.random.default_rng(1).integers(0, 256, (16, 24, 3), dtype=np.uint8)
    jit = Segmenter(model=net, precision="fp32", jit=True)
    for _ in range(3):  # the profiling executor optimises (and fuses, oneDNN) from the 2nd-3rd run
        a = jit.segment(img)
    b = Segmenter(model=net, precision="fp32", jit=False).segment(img)
    assert (a == b).mean() >= 0.999


@pytest.mark.skipif(not cpu_supports_bf16(), reason="CPU has no native bf16")
@pytest.mark.parametrize("jit", [False, True])
def test_bf16_matches_fp32_on_99_percent_of_pixels(jit):
    bf16, fp32 = _segmenters(jit)
    rng = np.random.default_rng(2)
    if DEFAULT_WEIGHTS.is_file():
        # a smooth, field-like image: brownish soil with green blobs
        img = np.zeros((64, 96, 3), np.uint8)
        img[:] = (120, 95, 70)
        yy, xx = np.mgrid[:64, :96]
        for cx, cy, r in rng.uniform((0, 0, 3), (96, 64, 10), size=(12, 3)):
            img[(xx - cx) ** 2 + (yy - cy) ** 2 < r * r] = (60, 130, 50)
        img = np.clip(img + rng.normal(0, 6, img.shape), 0, 255).astype(np.uint8)
    else:
        img = rng.integers(0, 256, (64, 96, 3), dtype=np.uint8)
    for _ in range(3 if jit else 1):  # TorchScript's profiling executor fuses (oneDNN) from the 2nd-3rd run
        a = bf16.segment(img)
    b = fp32.segment(img)
    assert (a == b).mean() >= 0.99


def test_resolve_precision():
    assert resolve_precision("fp32") == "fp32"
    assert resolve_precision("auto") in ("bf16", "fp32")
    with pytest.raises(ValueError, match="precision"):
        resolve_precision("fp16")


def test_warmup_traces_the_shape():
    torch.manual_seed(0)
    seg = Segmenter(model=ERFNet().eval(), precision="fp32")
    assert seg.warmup(16, 24) > 0
    assert (1, 16, 24, seg.threads) in seg._labellers  # one graph per input shape and thread count


def test_labels_do_not_depend_on_when_or_on_how_many_threads_the_graph_was_built():
    """A graph's first run is the profiling executor's unfused one; a mission whose thread budget
    changes mid-flight builds a new graph, and must not get other labels for it."""
    torch.manual_seed(0)
    seg = Segmenter(model=ERFNet().eval())
    img = np.random.default_rng(3).integers(0, 256, (40, 56, 3), dtype=np.uint8)
    first_labels, first_conf = seg.segment_with_confidence(img)
    again_labels, again_conf = seg.segment_with_confidence(img)
    before = torch.get_num_threads()
    try:
        seg._budget, seg.threads = None, 1
        torch.set_num_threads(1)
        one_labels, one_conf = seg.segment_with_confidence(img)
    finally:
        torch.set_num_threads(before)
    assert (1, 40, 56, 1) in seg._labellers
    assert np.array_equal(first_labels, again_labels) and np.array_equal(first_conf, again_conf)
    assert np.array_equal(one_labels, again_labels) and np.array_equal(one_conf, again_conf)
