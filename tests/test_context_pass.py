"""The context pass: a fine image also segmented shrunk to a coarser GSD, the two averaged."""
import json

import cv2
import numpy as np
import pytest
import torch

from perception.context_pass import SETTINGS as CONTEXT_PASS_SETTINGS
from perception.context_pass import ContextPass, from_metadata, fuse, shrink, shrunk_size
from perception.erfnet import ERFNet
from perception.inference import Segmenter
from perception.training.context_choice import Candidate, best, mission_score, score_candidates
from perception.validation_curve import levels_that_do_not_pay, validation_curve
from sim.core.resources import asset_path

CTX = ContextPass(0.025, 0.5)


def test_only_images_finer_than_the_context_gsd_get_a_pass():
    assert CTX.scale(0.01) == pytest.approx(0.4)
    assert CTX.scale(0.015) == pytest.approx(0.6)
    assert CTX.scale(0.024) is None  # less than 5 % finer: it would see the same
    assert CTX.scale(0.03) is None
    with pytest.raises(ValueError, match="gsd_m"):
        CTX.scale(0.0)


@pytest.mark.parametrize("gsd, weight", [(0.0, 0.5), (float("nan"), 0.5), (0.02, 0.0), (0.02, 1.0)])
def test_a_context_pass_refuses_a_gsd_or_weight_out_of_range(gsd, weight):
    with pytest.raises(ValueError, match="context pass"):
        ContextPass(gsd, weight)


def test_shrunk_sizes_are_multiples_of_8_and_steady_under_small_gsd_errors():
    assert shrunk_size(360, 480, 0.4) == (144, 192)
    assert shrunk_size(360, 480, 0.6) == (216, 288)
    assert shrunk_size(360, 480, 0.4 * 1.01) == (144, 192)  # a capture 1 % higher keeps its level's graph
    assert shrunk_size(20, 20, 0.01) == (8, 8)
    img = np.random.default_rng(0).integers(0, 256, (360, 480, 3), dtype=np.uint8)
    small = shrink(img, 0.4)
    assert small.shape == (144, 192, 3) and small.dtype == np.uint8 and small.flags.c_contiguous


def test_fuse_averages_the_upsampled_context_with_its_weight():
    fine = torch.tensor([[[0.6, 0.6], [0.6, 0.6]], [[0.4, 0.4], [0.4, 0.4]]])  # class 0 everywhere, margin 0.2
    context = torch.tensor([[[0.1]], [[0.9]]])  # one pixel: class 1, upsampled to 2 x 2
    labels, confidence = fuse(fine, context, 0.5)  # average: 0.35 / 0.65
    assert labels.tolist() == [[1, 1], [1, 1]]
    assert set(confidence.ravel().tolist()) <= {76, 77}  # 0.3 * 255 = 76.5, the margin of 0.65 over 0.35
    labels, _ = fuse(fine, context, 0.1)  # 0.55 / 0.45: the fine pass wins
    assert labels.tolist() == [[0, 0], [0, 0]]


def test_metadata_records_a_pass_or_none_and_malformed_ones_name_the_file():
    assert from_metadata({}, "w.json") is None
    assert from_metadata({"context_pass": {"gsd_cm": 2.5, "weight": 0.5}}, "w.json") == CTX
    with pytest.raises(ValueError, match="w.json.*context_pass"):
        from_metadata({"context_pass": {"gsd_cm": 2.5}}, "w.json")
    with pytest.raises(ValueError, match="w.json.*weight"):
        from_metadata({"context_pass": {"gsd_cm": 2.5, "weight": 2}}, "w.json")


def test_loading_weights_with_a_malformed_context_pass_fails_naming_the_metadata(tmp_path):
    from perception.weights import load_weights, metadata_path, save_weights

    path = save_weights(ERFNet(), tmp_path / "w.pt", {"input_normalisation": {"mean": [0.5] * 3, "std": [0.2] * 3},
                                                      "context_pass": {"gsd_cm": -1, "weight": 0.5}})
    with pytest.raises(ValueError, match=str(metadata_path(path).name)):
        load_weights(path)


def _segmenter(context):
    torch.manual_seed(0)
    return Segmenter(model=ERFNet().eval(), precision="fp32", jit=False, threads=1, context_pass=context)


def test_the_segmenter_averages_its_full_and_shrunk_passes_where_the_gsd_asks():
    seg = _segmenter(CTX)
    img = np.random.default_rng(1).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    labels, confidence = seg.segment_with_confidence(img, gsd_m=0.01)
    want_labels, want_conf = fuse(seg.probabilities(img), seg.probabilities(shrink(img, 0.4)), 0.5)
    assert np.array_equal(labels, want_labels) and np.array_equal(confidence, want_conf)
    single = seg.segment_with_confidence(img)  # no GSD: single pass
    coarse = seg.segment_with_confidence(img, gsd_m=0.03)  # coarser than the context GSD: single pass
    assert np.array_equal(single[0], coarse[0]) and np.array_equal(single[1], coarse[1])
    assert np.array_equal(single[0], seg.probabilities(img).argmax(0).numpy())
    batch = np.stack([img, img[::-1].copy()])
    lab, _ = seg.segment_with_confidence(batch, gsd_m=[0.01, 0.03])
    assert np.array_equal(lab[0], labels) and np.array_equal(lab[1], seg.segment_with_confidence(batch[1])[0])
    with pytest.raises(ValueError, match="gsd_m"):
        seg.segment_with_confidence(batch, gsd_m=[0.01])


def test_context_pass_off_and_the_identity_cache_keys_see():
    assert CONTEXT_PASS_SETTINGS == ("weights", "off")
    with pytest.raises(ValueError, match="context_pass"):
        _segmenter("sometimes")
    assert _segmenter("off").context is None and _segmenter("weights").context is None  # an in-memory net records none
    assert _segmenter(CTX).identity == "in-memory+context:0.025:0.5" and _segmenter("off").identity == "in-memory"


def test_the_mission_settings_offer_the_segmenters_context_pass_settings():
    from sim.mission.config import CONTEXT_PASSES

    assert CONTEXT_PASSES == CONTEXT_PASS_SETTINGS


def test_a_segmenter_running_the_pass_is_judged_on_its_curve():
    meta = {"val_miou_per_gsd_bin": {"v": {"1.0": 0.66, "2.0": 0.67, "3.0": 0.63}},
            "context_pass": {"gsd_cm": 2.5, "weight": 0.5, "val_miou_per_gsd_bin": {"v": {"1.0": 0.69, "2.0": 0.675, "3.0": 0.63}}}}
    assert [c.gsd_cm for c in levels_that_do_not_pay(meta, [1, 2, 3])] == [1.0]
    assert levels_that_do_not_pay(meta, [1, 2, 3], context_pass=True) == []
    assert list(validation_curve(meta, context_pass=True)[1]) == [0.69, 0.675, 0.63]


def test_the_choice_scores_every_candidate_on_the_same_renders_and_keeps_the_single_pass_on_ties():
    # a toy network: right on images smaller than 40 px wide (the shrunk pass), always "soil" at full size
    truth = np.zeros((48, 64), np.uint8)
    truth[:, 32:] = 2

    def probabilities(image):
        h, w = image.shape[:2]
        if w >= 40:
            p = np.zeros((3, h, w), np.float32)
            p[0] = 0.6
            p[2] = 0.4
        else:
            lab = cv2.resize(truth, (w, h), interpolation=cv2.INTER_NEAREST)
            p = np.eye(3, dtype=np.float32)[lab].transpose(2, 0, 1)
        return torch.from_numpy(p)

    samples = [("v", 0.01, np.zeros((48, 64, 3), np.uint8), truth), ("v", 0.03, np.zeros((48, 64, 3), np.uint8), truth)]
    cands = score_candidates(probabilities, samples, [ContextPass(0.025, 0.5), ContextPass(0.025, 0.1)])
    assert [c.context for c in cands] == [None, ContextPass(0.025, 0.5), ContextPass(0.025, 0.1)]
    assert cands[1].scores["v"]["1.0"]["miou"] > cands[0].scores["v"]["1.0"]["miou"]
    assert cands[2].scores["v"]["1.0"]["miou"] == cands[0].scores["v"]["1.0"]["miou"]  # 0.1 cannot outvote 0.6
    assert cands[1].scores["v"]["3.0"]["confusion"] == cands[0].scores["v"]["3.0"]["confusion"]  # 3 cm/px: no pass
    assert best(cands).context == ContextPass(0.025, 0.5)
    assert best([cands[0], cands[2]]).context is None
    assert mission_score({"v": {"1.0": {"miou": 0.6}, "3.5": {"miou": 0.0}}}) == 0.6  # 3.5 is no mission bin
    with pytest.raises(ValueError, match="mission bins"):
        mission_score({"v": {"3.5": {"miou": 0.5}}})
    assert isinstance(cands[0], Candidate) and cands[0].curve()["v"].keys() == {"1.0", "3.0"}


def test_the_cli_writes_the_chosen_pass_and_refuses_training_fields(tmp_path, capsys):
    from perception.training.dataset import MANIFEST
    from perception.weights import load_metadata, save_weights
    from sim.cli.context_pass import main

    torch.manual_seed(0)
    weights = save_weights(ERFNet(), tmp_path / "w.pt", {"input_normalisation": {"mean": [0.5] * 3, "std": [0.2] * 3},
                                                         "training_fields": ["train-field"]})
    data = tmp_path / "val"
    (data / "rgb").mkdir(parents=True)
    (data / "labels").mkdir()
    rng = np.random.default_rng(2)
    lines = []
    for i, gsd in enumerate((0.01, 0.03)):
        cv2.imwrite(str(data / "rgb" / f"{i}.png"), rng.integers(0, 256, (48, 64, 3), dtype=np.uint8))
        cv2.imwrite(str(data / "labels" / f"{i}.png"), rng.integers(0, 3, (48, 64), dtype=np.uint8))
        lines.append(json.dumps({"index": i, "field": "val-field", "gsd_m": gsd, "rgb": f"rgb/{i}.png",
                                 "labels": f"labels/{i}.png"}))
    (data / MANIFEST).write_text("\n".join(lines) + "\n")
    out = tmp_path / "w2.pt"
    assert main(["--weights", str(weights), "--val", str(data), "--out", str(out), "--gsds", "2.5",
                 "--shares", "0.5", "--min-gain", "-1"]) == 0
    record = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    meta = load_metadata(out)
    assert out.read_bytes() == weights.read_bytes()
    assert meta["context_pass"]["chosen_on"] == ["val-field"] and meta["context_pass"]["gsd_cm"] == 2.5  # any gain will do
    assert record["context_pass"]["candidates"] == [{"gsd_cm": 2.5, "weight": 0.5, "score": record["context_pass"]["score"]}]
    assert main(["--weights", str(weights), "--val", str(data), "--out", str(out), "--gsds", "2.5",
                 "--shares", "0.5", "--min-gain", "1"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["context_pass"] is None
    assert "context_pass" not in load_metadata(out)  # no gain of 1 mIoU: none recorded, the earlier one removed
    (data / MANIFEST).write_text(lines[0].replace("val-field", "train-field") + "\n")
    assert main(["--weights", str(weights), "--val", str(data), "--out", str(tmp_path / "w3.pt")]) == 2
    assert "trained on" in capsys.readouterr().err and not (tmp_path / "w3.pt").exists()


def test_the_shipped_cir_weights_carry_a_context_pass_chosen_on_their_validation_field():
    meta = json.loads(asset_path("erfnet_cir_weights.json").read_text())
    assert from_metadata(meta, "cir") == CTX
    assert meta["context_pass"]["chosen_on"] == meta["validation_fields"]
    assert meta["context_pass"]["score"] > meta["context_pass"]["single_pass_score"]
    rgb = json.loads(asset_path("erfnet_weights.json").read_text())
    assert from_metadata(rgb, "rgb") is None


def test_warmup_builds_the_context_graphs_so_a_capture_a_little_off_its_level_traces_nothing():
    seg = _segmenter(CTX)
    seg.warmup(48, 64, gsds_m=[0.01, 0.015, 0.03])
    built = set(seg._labellers)
    assert (1, 16, 24, seg.threads, "p") in built and (1, 32, 40, seg.threads, "p") in built  # 1 and 1.5 cm/px
    img = np.random.default_rng(3).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    seg.segment_with_confidence(img, gsd_m=0.0101)  # flown 1 % high
    assert set(seg._labellers) == built
