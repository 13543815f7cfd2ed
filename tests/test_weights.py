"""Weights save / load round trip and every error case."""
from __future__ import annotations

import json

import pytest
import torch

from perception.erfnet import ERFNet
from perception.weights import DEFAULT_WEIGHTS, load_metadata, load_weights, metadata_path, save_weights

NORM = {"mean": [0.5, 0.4, 0.3], "std": [0.2, 0.2, 0.2]}


def _saved(tmp_path):
    torch.manual_seed(0)
    net = ERFNet()
    path = save_weights(net, tmp_path / "w.pt", {"input_normalisation": NORM, "epochs": 2, "val": float("nan")})
    return net, path


def test_round_trip(tmp_path):
    net, path = _saved(tmp_path)
    loaded, meta = load_weights(path)
    for k, v in net.state_dict().items():
        assert torch.equal(v, loaded.state_dict()[k]), k
    assert meta["input_normalisation"] == NORM
    assert meta["parameter_count"] == sum(p.numel() for p in net.parameters())
    assert meta["epochs"] == 2 and meta["val"] is None  # NaN stored as null (strict JSON)
    assert not loaded.training
    assert metadata_path(path).name == "w.json"


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        load_weights(tmp_path / "nope.pt")


def test_missing_metadata(tmp_path):
    _, path = _saved(tmp_path)
    metadata_path(path).unlink()
    with pytest.raises(FileNotFoundError, match="w.json"):
        load_weights(path)


def test_corrupt_file(tmp_path):
    _, path = _saved(tmp_path)
    path.write_bytes(b"this is not a torch file")
    with pytest.raises(ValueError, match="corrupt"):
        load_weights(path)


def test_corrupt_metadata(tmp_path):
    _, path = _saved(tmp_path)
    metadata_path(path).write_text("{not json")
    with pytest.raises(ValueError, match="w.json"):
        load_metadata(path)
    metadata_path(path).write_text(json.dumps({"input_normalisation": {"mean": [0.5], "std": [1]}}))
    with pytest.raises(ValueError, match="normalisation"):
        load_metadata(path)


def test_mismatched_keys_and_shapes(tmp_path):
    _, path = _saved(tmp_path)
    state = torch.load(path, weights_only=True)
    bad_keys = dict(state)
    bad_keys.pop(next(iter(bad_keys)))
    torch.save(bad_keys, path)
    with pytest.raises(ValueError, match="missing keys"):
        load_weights(path)
    bad_shape = dict(state)
    bad_shape["decoder.output_conv.bias"] = torch.zeros(5)
    torch.save(bad_shape, path)
    with pytest.raises(ValueError, match="wrong shape"):
        load_weights(path)
    torch.save([1, 2, 3], path)
    with pytest.raises(ValueError, match="state dict"):
        load_weights(path)


@pytest.mark.skipif(not DEFAULT_WEIGHTS.is_file(), reason="no shipped weights yet")
def test_shipped_weights_load_and_are_small():
    net, meta = load_weights()
    assert DEFAULT_WEIGHTS.stat().st_size <= 10 * 1024 * 1024
    for key in ("training_fields", "training_pairs", "epochs", "input_normalisation", "val_miou_per_gsd_bin", "parameter_count"):
        assert key in meta, key


def test_subnormal_weights_are_flushed_to_zero():
    import torch

    from perception.weights import flush_subnormals

    tiny = torch.finfo(torch.float32).tiny
    state = {"w": torch.tensor([1e-40, -3e-39, tiny, 0.5]), "n": torch.tensor([3], dtype=torch.int64)}
    out = flush_subnormals(state)
    assert out["w"].tolist() == [0.0, 0.0, tiny, 0.5]
    assert out["n"].tolist() == [3]
