"""Render dataset generator: poses, region masking and a consistent manifest on a tiny field."""
from __future__ import annotations

import json

import numpy as np
import pytest

from perception.training.dataset import (
    MANIFEST,
    SUMMARY,
    Source,
    footprint_half_extents,
    generate_dataset,
    load_pair,
    max_gsd_for_region,
    read_manifest,
    sample_pose,
)
from sim.core.camera import CameraModel, image_to_ground
from sim.core.capture import ground_mask
from sim.core.classes import IGNORE
from sim.core.field import Field
from sim.core.geometry import Rect
from sim.core.pose import Pose


def test_sample_pose_footprint_inside_region():
    cam = CameraModel()
    region = Rect(0.0, 0.0, 30.0, 20.0)
    rng = np.random.default_rng(0)
    for gsd in (0.008, 0.02, 0.035):
        for _ in range(20):
            pose = sample_pose(rng, cam, region, gsd)
            assert cam.gsd(pose.z) == pytest.approx(gsd)
            ex, ey = footprint_half_extents(cam, pose.z, pose.yaw)
            assert region.x0 - 1e-9 <= pose.x - ex and pose.x + ex <= region.x1 + 1e-9
            assert region.y0 - 1e-9 <= pose.y - ey and pose.y + ey <= region.y1 + 1e-9


def test_sample_pose_falls_back_when_region_too_small():
    cam = CameraModel()
    region = Rect(0.0, 0.0, 7.0, 9.0)
    pose = sample_pose(np.random.default_rng(1), cam, region, 0.035)
    assert region.x0 <= pose.x <= region.x1 and region.y0 <= pose.y <= region.y1
    assert max_gsd_for_region(cam, region) == pytest.approx(1.25 * 7.0 / 360)


def test_ground_mask_matches_projection():
    field = Field("f", np.zeros((200, 300, 3), np.uint8), np.zeros((200, 300), np.uint8), 0.01)
    cam = CameraModel(image_width_px=40, image_height_px=30)
    pose = Pose(1.5, 1.0, 1.0, yaw=0.3)
    h = field.world_to_pixel_matrix() @ image_to_ground(cam, pose)
    region = Rect(1.5, 0.0, 3.0, 2.0)  # east half of the footprint
    mask = ground_mask(field, h, 40, 30, Rect(region.x0, region.y0, region.x1, region.y1))
    g = image_to_ground(cam, pose)
    for (r, c) in [(0, 0), (15, 20), (29, 39), (5, 33)]:
        x, y, _ = g @ np.array([c + 0.5, r + 0.5, 1.0])
        assert mask[r, c] == (region.x0 <= x <= region.x1 and region.y0 <= y <= region.y1)
    assert 0.3 < mask.mean() < 0.7


def _tiny_field() -> Field:
    """A 4 m x 3 m field at 1 cm/px: soil with crop squares and weed dots."""
    h, w = 300, 400
    labels = np.zeros((h, w), np.uint8)
    labels[20::50, :] = 1
    labels[:, 30::70] = 2
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[labels == 0] = (120, 90, 60)
    rgb[labels == 1] = (40, 140, 40)
    rgb[labels == 2] = (90, 160, 30)
    return Field("tiny", rgb, labels, 0.01)


def test_generator_writes_consistent_manifest(tmp_path):
    pytest.importorskip("sim.world.world")
    field = _tiny_field()
    cam = CameraModel(image_width_px=48, image_height_px=36)
    src = Source("tiny", lambda: field, lambda f: Rect(0.0, 0.0, 3.0, 3.0))
    manifest = generate_dataset(tmp_path, [src], 5, gsd_range=(0.01, 0.02), camera=cam, seed=3, progress=False)
    assert manifest == tmp_path / MANIFEST
    records = read_manifest(tmp_path)
    assert len(records) == 5
    summary = json.loads((tmp_path / SUMMARY).read_text())
    assert summary["samples"] == 5 and summary["per_field"] == {"tiny": 5}
    total = {k: 0 for k in ("soil", "crop", "weed", "ignore")}
    for i, rec in enumerate(records):
        assert rec["index"] == i and rec["field"] == "tiny"
        assert 0.01 - 1e-9 <= rec["gsd_m"] <= 0.02 + 1e-9
        assert cam.gsd(rec["pose"]["z"]) == pytest.approx(rec["gsd_m"])
        rgb, labels = load_pair(tmp_path, rec)
        assert rgb.shape == (36, 48, 3) and labels.shape == (36, 48)
        assert set(np.unique(labels)) <= {0, 1, 2, IGNORE}
        for name, value in zip(("soil", "crop", "weed", "ignore"), (0, 1, 2, IGNORE)):
            total[name] += int((labels == value).sum())
    assert summary["label_counts"] == total
    assert total["crop"] > 0 and total["soil"] > 0


def test_read_manifest_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="manifest"):
        read_manifest(tmp_path)
    (tmp_path / MANIFEST).write_text('{"rgb": "a.png"}\n')
    with pytest.raises(ValueError, match="bad manifest record"):
        read_manifest(tmp_path)
    with pytest.raises(FileNotFoundError, match="missing"):
        load_pair(tmp_path, {"rgb": "rgb/x.png", "labels": "labels/x.png"})


def test_training_smoke_run_writes_loadable_weights(tmp_path):
    """Two steps of perception.training.train on a tiny render set: checkpoint, resume and weights + metadata."""
    pytest.importorskip("sim.world.world")
    from perception.training.train import enet_class_weights, poly_lr
    from sim.cli.train_net import main
    from perception.weights import load_weights

    w = enet_class_weights(np.array([90.0, 9.0, 1.0]))
    assert w[0] < w[1] < w[2]
    assert poly_lr(1.0, 0.0) == 1.0 and poly_lr(1.0, 1.0) == pytest.approx(0.01)
    field = _tiny_field()
    cam = CameraModel(image_width_px=48, image_height_px=36)
    src = Source("tiny", lambda: field)
    data = tmp_path / "data"
    generate_dataset(data, [src], 4, gsd_range=(0.01, 0.02), camera=cam, seed=0, progress=False)
    out, ckpt = tmp_path / "w.pt", tmp_path / "ck.pt"
    common = ["--data", str(data), "--out", str(out), "--checkpoint", str(ckpt), "--batch-size", "2",
              "--crop", "32", "--workers", "0", "--threads", "1", "--epochs", "2"]
    import torch

    threads = torch.get_num_threads()
    try:
        assert main(common + ["--max-steps", "1"]) == 0
        assert main(common + ["--resume", "--max-steps", "2"]) == 0
    finally:
        torch.set_num_threads(threads)
    net, meta = load_weights(out)
    assert meta["steps"] == 2 and meta["training_pairs"] == 4 and meta["training_fields"] == ["tiny"]
    assert meta["parameter_count"] == sum(p.numel() for p in net.parameters())


def test_focused_crop_contains_the_focus_class():
    from perception.training.train import random_crop

    labels = np.zeros((100, 120), np.uint8)
    labels[93, 7] = 2  # one weed pixel near a corner
    rgb = np.zeros((100, 120, 3), np.uint8)
    rng = np.random.default_rng(0)
    for _ in range(20):
        _, lab = random_crop(rgb, labels, 32, rng, focus_class=2)
        assert lab.shape == (32, 32) and (lab == 2).sum() == 1
    # without the class in the image the crop is uniform, and still the right size
    _, lab = random_crop(rgb, np.zeros_like(labels), 32, rng, focus_class=2)
    assert lab.shape == (32, 32)


def test_training_from_init_weights_keeps_lineage_and_normalisation(tmp_path):
    pytest.importorskip("sim.world.world")
    import torch

    from sim.cli.train_net import main
    from perception.weights import load_metadata

    field = _tiny_field()
    cam = CameraModel(image_width_px=48, image_height_px=36)
    data = tmp_path / "data"
    generate_dataset(data, [Source("tiny", lambda: field)], 4, gsd_range=(0.01, 0.02), camera=cam, seed=0, progress=False)
    common = ["--data", str(data), "--checkpoint", str(tmp_path / "ck.pt"), "--batch-size", "2",
              "--crop", "32", "--workers", "0", "--threads", "1", "--epochs", "1", "--max-steps", "1"]
    threads = torch.get_num_threads()
    try:
        assert main(common + ["--out", str(tmp_path / "a.pt")]) == 0
        assert main(common + ["--out", str(tmp_path / "b.pt"), "--init-weights", str(tmp_path / "a.pt"),
                              "--class-weight-power", "0.5", "--weed-focus", "0.5"]) == 0
    finally:
        torch.set_num_threads(threads)
    a, b = load_metadata(tmp_path / "a.pt"), load_metadata(tmp_path / "b.pt")
    assert b["input_normalisation"] == a["input_normalisation"]
    assert [st["weights"] for st in b["lineage"]] == ["a.pt"] and b["steps_total"] == a["steps"] + b["steps"]
    assert b["class_weights"] == pytest.approx(np.sqrt(a["class_weights"]), rel=1e-5)
    with pytest.raises(SystemExit):
        main(common + ["--out", str(tmp_path / "c.pt"), "--init-weights", str(tmp_path / "a.pt"), "--resume"])


def test_gsd_sampling_log_draws_the_fine_end_more_densely():
    from perception.training.dataset import sample_gsds

    rng = np.random.default_rng(0)
    uni, log = sample_gsds(rng, 0.01, 0.035, 20000), sample_gsds(rng, 0.01, 0.035, 20000, "log")
    for g in (uni, log):
        assert g.min() >= 0.01 and g.max() <= 0.035
    assert np.mean(log < 0.015) > 1.4 * np.mean(uni < 0.015)  # log: ln1.5/ln3.5 = 32 %, uniform 20 %
    assert abs(np.median(log) - np.sqrt(0.01 * 0.035)) < 5e-4  # log-uniform: the geometric mean is the median
    with pytest.raises(ValueError, match="gsd_sampling"):
        sample_gsds(rng, 0.01, 0.035, 3, "square")
