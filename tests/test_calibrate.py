"""Logit-bias calibration: the search finds a known shift, folding equals adding, the CLI refuses leaks."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from perception.erfnet import ERFNet
from perception.training.calibrate import binned_miou, fold_logit_bias, search_logit_bias
from sim.cli.calibrate import main


def _shifted_logits(shift_weed: float, n: int = 4000, seed: int = 0):
    """One-hot-ish logits of known labels with noise, then weed logits raised by shift_weed."""
    rng = np.random.default_rng(seed)
    labels = rng.choice(3, size=n, p=[0.8, 0.15, 0.05])
    logits = rng.normal(0.0, 0.6, size=(n, 3)).astype(np.float32)
    logits[np.arange(n), labels] += 2.0
    logits[:, 2] += shift_weed
    return torch.from_numpy(logits), torch.from_numpy(labels)


def test_search_undoes_a_known_shift():
    logits, labels = _shifted_logits(1.5)
    lb, yb = {"1.0": logits}, {"1.0": labels}
    before, _ = binned_miou(lb, yb, (0.0, 0.0, 0.0))
    bias, after = search_logit_bias(lb, yb, grid=np.round(np.arange(-2.5, 1.01, 0.25), 3))
    assert after > before + 0.05
    assert bias[0] == 0.0 and bias[2] == pytest.approx(-1.5, abs=0.5) and abs(bias[1]) <= 0.5


def test_search_keeps_zero_when_no_offset_helps():
    labels = torch.tensor([0, 0, 0, 1, 1, 2])
    logits = torch.nn.functional.one_hot(labels, 3).float() * 3.0  # perfect, with a wide margin
    bias, score = search_logit_bias({"2.0": logits}, {"2.0": labels}, grid=(-0.5, 0.0, 0.5))
    assert np.allclose(bias, 0.0) and score == pytest.approx(1.0)


def test_fold_equals_adding_to_the_logits():
    torch.manual_seed(0)
    net = ERFNet().eval()
    x = torch.randn(1, 3, 32, 40)
    with torch.no_grad():
        before = net(x)
        fold_logit_bias(net, [0.0, -0.7, -1.9])
        after = net(x)
    assert torch.allclose(after - before, torch.tensor([0.0, -0.7, -1.9]).view(1, 3, 1, 1), atol=1e-5)
    with pytest.raises(ValueError, match="shape"):
        fold_logit_bias(net, [0.0, 1.0])


def test_cli_refuses_missing_data_and_fields_seen_in_training(tmp_path, capsys):
    from perception.training.dataset import MANIFEST
    from perception.weights import save_weights

    weights = tmp_path / "w.pt"
    save_weights(ERFNet(), weights, {"input_normalisation": {"mean": [0.5] * 3, "std": [0.1] * 3},
                                     "training_fields": ["synthetic:101:30x20"]})
    assert main(["--weights", str(weights), "--data", str(tmp_path / "none"), "--out", str(tmp_path / "c.pt")]) == 2
    assert "manifest" in capsys.readouterr().err
    data = tmp_path / "data"
    data.mkdir()
    rec = {"index": 0, "field": "synthetic:101:30x20", "gsd_m": 0.01, "rgb": "rgb/0.png", "labels": "labels/0.png",
           "pose": {"x": 0, "y": 0, "z": 5, "yaw": 0}}
    (data / MANIFEST).write_text(json.dumps(rec) + "\n")
    assert main(["--weights", str(weights), "--data", str(data), "--out", str(tmp_path / "c.pt")]) == 2
    assert "trained or validated on" in capsys.readouterr().err
    assert not (tmp_path / "c.pt").exists()
