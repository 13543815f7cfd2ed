"""The conductor's pure parts, the command line, and tiny end-to-end missions per strategy."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from perception.regions import observe_region, region_summary
from perception.weights import DEFAULT_WEIGHTS, weights_for_bands
from sim.mission.config import parse_setting
from sim.core.camera import CameraModel
from sim.core.capture import Capture, pixels_inside
from sim.core.field import Field
from sim.core.geometry import Rect
from sim.core.pose import Pose
from sim.mission.config import MissionConfig
from sim.mission.records import Compute
from sim.cli.run import EXIT_BAD_INPUT, main
from sim.world.render import image_to_field_matrix


def _flat_field(width_px=400, height_px=300, gsd=0.01) -> Field:
    rgb = np.zeros((height_px, width_px, 3), np.uint8)
    labels = np.zeros((height_px, width_px), np.uint8)
    labels[:, width_px // 2:] = 1  # east half crop
    return Field("flat", rgb, labels, gsd)


def _capture(field: Field, camera: CameraModel, pose: Pose) -> Capture:
    h2f = image_to_field_matrix(field, camera, pose)
    labels = np.zeros((camera.image_height_px, camera.image_width_px), np.uint8)
    return Capture(np.zeros(labels.shape + (3,), np.uint8), labels, pose, camera.gsd(pose.z), h2f)


def test_pixels_inside_selects_the_rectangle():
    field = _flat_field()
    camera = CameraModel(image_width_px=48, image_height_px=36)
    pose = Pose(2.0, 1.5, camera.altitude_for_gsd(0.05))  # footprint 2.4 x 1.8 m around (2, 1.5)
    mask = pixels_inside(_capture(field, camera, pose), field, Rect(2.0, 0.0, 4.0, 3.0))
    assert mask.shape == (36, 48)
    assert mask[:, 24:].all() and not mask[:, :24].any()  # east half of the image only


def test_observe_region_pools_only_pixels_in_the_region_and_field():
    field = _flat_field()
    camera = CameraModel(image_width_px=48, image_height_px=36)
    pose = Pose(3.9, 1.5, camera.altitude_for_gsd(0.05))  # half the footprint past the east edge (x = 4 m)
    cap = _capture(field, camera, pose)
    truth = np.where(np.arange(48)[None, :] < 24, 1, 255).astype(np.uint8).repeat(36, 0)
    cap = Capture(cap.rgb, truth, cap.pose, cap.gsd_m, cap.image_to_field)
    pred = np.ones((36, 48), np.uint8)  # everything predicted crop, also beyond the field
    obs = observe_region([cap], [pred], field, Rect(0.0, 0.0, 10.0, 3.0))
    assert obs.pixels == 36 * 26  # image spans x 2.7..5.1 m at 5 cm/px: 26 columns inside x < 4 m
    assert obs.sigma == pytest.approx(1.0)
    assert obs.confusion[1, 1] == 36 * 24  # truth 255 (ignore) on the other two columns
    pred0 = np.zeros((36, 48), np.uint8)
    assert observe_region([cap], [pred0], field, Rect(0.0, 0.0, 10.0, 3.0)).sigma == 0.0


def test_region_summary_equals_the_pooled_observation():
    field = _flat_field()
    camera = CameraModel(image_width_px=48, image_height_px=36)
    cap = _capture(field, camera, Pose(3.0, 1.5, camera.altitude_for_gsd(0.05), yaw=0.4))
    rng = np.random.default_rng(0)
    pred = rng.integers(0, 3, (36, 48)).astype(np.uint8)
    confidence = rng.integers(0, 256, (36, 48)).astype(np.uint8)
    for rect in (Rect(0.0, 0.0, 10.0, 3.0), Rect(2.5, 1.0, 3.5, 2.0)):
        one = region_summary(cap, pred, confidence, field, rect)
        pooled = observe_region([cap], [pred], field, rect, confidences=[confidence])
        assert (one.crop, one.weed, one.uncertainty) == pytest.approx((pooled.crop, pooled.weed, pooled.uncertainty))
        assert one.sigma == pytest.approx(pooled.sigma) and 0.0 < one.uncertainty < 1.0
    with pytest.raises(ValueError, match="outside the field"):
        region_summary(cap, pred, confidence, field, Rect(20.0, 20.0, 21.0, 21.0))


def test_compute_charges_cpu_time_per_thread_not_waiting():
    import time

    with Compute(threads=2) as idle:
        time.sleep(0.05)  # waiting: wall time passes, no CPU time
    assert idle.wall_s >= 0.05 and idle.network_s < 0.01
    with Compute(threads=1) as busy:
        t0 = time.process_time()
        while time.process_time() - t0 < 0.03:
            pass
    assert 0.03 <= busy.network_s + 1e-3 and busy.network_s <= busy.wall_s  # its CPU time, however loaded the machine


def test_compute_time_parsing():
    assert parse_setting("compute_time_s", "measured") is None
    assert parse_setting("compute_time_s", "0.25") == 0.25
    for bad in ("-1", "nan", "soon"):
        with pytest.raises(Exception):
            parse_setting("compute_time_s", bad)


def test_config_rejects_unknown_strategy_and_misplaced_gsd():
    with pytest.raises(ValueError, match="unknown strategy"):
        MissionConfig(strategy="spiral")
    with pytest.raises(ValueError, match="--gsd: applies to --strategy lawnmower"):
        MissionConfig(strategy="adaptive", lawnmower_gsd_cm=1.0)
    assert MissionConfig(seed=5).field_spec == "synthetic:5"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--strategy", "adaptive", "--gsd-levels", "0.1,3.0"], "safety floor"),
        (["--strategy", "adaptive", "--gsd-levels", "3.0"], "at least two levels"),
        (["--strategy", "lawnmower", "--gsd", "500"], "ceiling"),
        (["--strategy", "adaptive", "--video", "out.avi"], "--video"),
    ],
)
def test_bad_input_exits_non_zero_and_writes_nothing(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    rc = main(argv + ["--out", str(out), "--no-progress"])
    assert rc == EXIT_BAD_INPUT
    assert message in capsys.readouterr().err
    assert not (out / "results.json").exists()


@pytest.mark.skipif(torch.cuda.is_available(), reason="torch sees a GPU here")
def test_cuda_without_a_gpu_and_a_bad_precision_variable_exit_before_loading(tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    assert main(["--strategy", "lawnmower", "--device", "cuda", "--out", str(out), "--no-progress"]) == EXIT_BAD_INPUT
    assert "--device: cuda asked for, but torch" in capsys.readouterr().err
    monkeypatch.setenv("UAVSIM_PRECISION", "fp16")
    assert main(["--strategy", "lawnmower", "--out", str(out), "--no-progress"]) == EXIT_BAD_INPUT
    assert "$UAVSIM_PRECISION: expected one of auto, bf16, fp32, got 'fp16'" in capsys.readouterr().err
    assert not (out / "results.json").exists()


def test_unknown_strategy_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--strategy", "spiral"])
    assert exc.value.code == 2


def test_unreadable_weights_and_missing_field_exit_non_zero(tmp_path, capsys):
    bad = tmp_path / "broken.pt"
    bad.write_bytes(b"not a checkpoint")
    out = tmp_path / "out"
    rc = main(["--strategy", "lawnmower", "--field", "synthetic:3:6x4", "--weights", str(bad),
               "--out", str(out), "--no-progress"])
    assert rc == EXIT_BAD_INPUT and "broken.pt" in capsys.readouterr().err
    rc = main(["--strategy", "lawnmower", "--field", str(tmp_path / "nowhere"), "--out", str(out), "--no-progress"])
    assert rc == EXIT_BAD_INPUT and "nowhere" in capsys.readouterr().err
    assert not (out / "results.json").exists()


def test_init_field_without_labels_is_refused(tmp_path, capsys):
    from sim.world.field_io import save_field_folder

    rgb = np.full((200, 300, 3), 90, np.uint8)
    folder = save_field_folder(Field("unlabelled", rgb, np.full((200, 300), 255, np.uint8), 0.01), tmp_path / "unl")
    out = tmp_path / "out"
    rc = main(["--strategy", "adaptive", "--init-field", str(folder), "--field", "synthetic:3:6x4",
               "--gsd-levels", "1.0,2.0", "--out", str(out), "--no-progress"])
    assert rc == EXIT_BAD_INPUT
    assert "no ground-truth labels" in capsys.readouterr().err
    assert not (out / "results.json").exists()


def test_fields_and_network_of_different_bands_stop_before_take_off(tmp_path, capsys):
    from sim.world.field_io import save_field_folder

    rgb = np.full((200, 300, 3), 90, np.uint8)
    cir = save_field_folder(Field("cir", rgb, np.zeros((200, 300), np.uint8), 0.01, bands=("nir", "red", "green")),
                            tmp_path / "cir")
    out = tmp_path / "out"
    rc = main(["--strategy", "lawnmower", "--field", str(cir), "--weights", str(DEFAULT_WEIGHTS), "--gsd", "3",
               "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == EXIT_BAD_INPUT and "nir/red/green" in err and "red/green/blue" in err
    # the init field is checked too, with the weights chosen from the mission field's bands
    rc = main(["--strategy", "adaptive", "--field", "synthetic:3:6x4", "--init-field", str(cir),
               "--gsd-levels", "1.0,2.0", "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == EXIT_BAD_INPUT and "--init-field cir" in err and "nir/red/green" in err
    assert not (out / "results.json").exists()


def test_weights_are_chosen_from_the_bands():
    assert weights_for_bands(("red", "green", "blue")) == DEFAULT_WEIGHTS
    assert weights_for_bands(("nir", "red", "green")).name == "erfnet_cir_weights.pt"
    with pytest.raises(ValueError, match="no shipped weights for bands red/edge/nir"):
        weights_for_bands(("red", "edge", "nir"))


def test_a_level_finer_than_the_field_is_refused(capsys, tmp_path):
    from sim.world.field_io import save_field_folder

    coarse = save_field_folder(Field("coarse", np.full((200, 300, 3), 90, np.uint8), np.zeros((200, 300), np.uint8), 0.02),
                               tmp_path / "coarse")
    rc = main(["--strategy", "lawnmower", "--gsd", "1.5", "--field", str(coarse), "--out", str(tmp_path / "o"),
               "--no-progress"])
    err = capsys.readouterr().err
    assert rc == EXIT_BAD_INPUT and "--gsd: 1.5 cm/px is finer than --field coarse's own 2 cm/px" in err
    rc = main(["--strategy", "adaptive", "--gsd-levels", "1,2,3", "--field", str(coarse), "--out", str(tmp_path / "o"),
               "--no-progress"])
    assert rc == EXIT_BAD_INPUT and "--gsd-levels: 1 cm/px is finer" in capsys.readouterr().err


TINY = ["--field", "synthetic:3:16x10", "--init-field", "synthetic:4:16x10", "--gsd-levels", "1.0,2.0,3.0",
        "--compute-time", "0.05", "--no-progress"]


@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["lawnmower", "adaptive", "non-adaptive", "linear"])
def test_tiny_mission_end_to_end(tmp_path, strategy):
    out = tmp_path / strategy
    rc = main(["--strategy", strategy, *TINY, "--out", str(out)])
    assert rc == 0
    res = json.loads((out / "results.json").read_text())
    assert res["status"] == "completed" and res["strategy"] == strategy
    assert res["precision"] in ("fp32", "bf16") and res["precision_reason"] and res["device"] in ("cpu", "cuda")
    for key in ("miou", "miou_interest", "iou", "time_s", "analytic_flight_time_s", "waypoints", "images",
                "images_per_gsd", "distance_m", "physics_steps", "wall_s", "per_image", "field", "seed"):
        assert key in res, key
    t = res["time_s"]
    assert t["total"] == pytest.approx(t["flight"] + t["segmentation"] + t["planning"], abs=0.05)
    assert t["segmentation"] == pytest.approx(0.05 * res["images"], abs=0.01 * res["images"] + 0.01)
    assert 0.0 <= res["miou"] <= 1.0 and math.isfinite(res["miou"])
    assert res["images"] == len(res["per_image"]) >= 2
    assert res["max_capture_speed_mps"] < 0.1
    assert res["physics_steps"] * (1 / 240) == pytest.approx(t["total"], abs=0.01)
    if strategy == "lawnmower":
        assert list(res["images_per_gsd"]) == ["3.00"]
    for name in ("trajectory.png", "map.png", "map.npz", "telemetry.npz", "telemetry.csv"):
        assert (out / name).stat().st_size > 0
    coverage = [row for row in res["per_image"] if row["kind"] == "coverage"]
    if strategy == "lawnmower":
        assert all("decision" not in row for row in coverage)
    else:  # every coverage image says what was decided there and why
        assert all(isinstance(row["decision"]["descend"], bool) and row["decision"]["reason"] for row in coverage)


@pytest.mark.slow
def test_a_shipped_initialisation_is_used_when_the_cache_lacks_it(tmp_path, monkeypatch):
    import shutil

    from perception.inference import Segmenter
    from perception.weights import weights_for_bands
    from planner.altitudes import altitude_levels
    from sim.core.camera import CameraModel
    from sim.mission import offline_init
    from sim.world.field_io import resolve_field

    field = resolve_field("synthetic:4:16x10", cache_dir=tmp_path / "fields")
    levels = altitude_levels(CameraModel(), (1.0, 2.0, 3.0))
    segmenter = Segmenter(weights_for_bands(field.bands))
    first, cached = offline_init.initialisation_data(field, levels, segmenter, cache_dir=tmp_path / "a")
    assert not cached
    (entry,) = (tmp_path / "a" / "init").iterdir()
    shipped = tmp_path / "assets"
    shipped.mkdir()
    shutil.copy(entry, shipped / offline_init.shipped_name(field, entry.stem.rsplit("-", 1)[1]))
    monkeypatch.setattr(offline_init, "assets_dir", lambda: shipped)
    again, cached = offline_init.initialisation_data(field, levels, segmenter, cache_dir=tmp_path / "b")
    assert cached and again.to_json() == first.to_json()
    assert not (tmp_path / "b" / "init").exists()  # read from the assets, nothing computed or written


def test_map_scores_in_a_region_only_count_its_cells():
    from perception.field_map import FieldMap
    from perception.regions import map_scores_in

    field = _flat_field()  # 4 m x 3 m at 1 cm/px, east half crop
    fmap = FieldMap.for_field(field, 0.02)
    fmap.labels[:] = field.labels[1::2, 1::2]  # a perfect map ...
    fmap.labels[:, :50] = 1  # ... except the western quarter, wrongly crop
    whole = fmap.evaluate(field.labels)
    east = map_scores_in(fmap, field, Rect(2.0, 0.0, 4.0, 3.0))
    assert east.miou == pytest.approx(1.0)  # soil absent there: NaN, excluded
    assert whole.miou < 0.9
    with pytest.raises(ValueError, match="no map cell"):
        map_scores_in(fmap, field, Rect(10.0, 10.0, 11.0, 11.0))


STEP_CONFIG = dict(field="synthetic:3:16x10", init_field="synthetic:4:16x10", gsd_levels_cm=(1.0, 2.0, 3.0),
                   compute_time_s=0.05)


@pytest.mark.slow
def test_a_mission_steps_from_outside_as_run_flies_it():
    """reset/step driven by hand with the strategy's own rule flies the same mission as run():
    the same images, decisions, time and map; the rewards add up to the objective's rise."""
    from planner.decision import Decision
    from sim.mission.conductor import Mission

    config = MissionConfig(strategy="adaptive-field", price_scale=0.0, **STEP_CONFIG)  # price 0: it descends
    flown = Mission(config).run()
    mission = Mission(config)
    obs = mission.reset()
    first = obs.objective
    assert obs.region_index == 0 and obs.coverage_stops == 2 and not obs.done
    assert obs.record.kind == "coverage" and obs.capture.rgb.shape == (360, 480, 3)
    rule = mission._episode.rule
    mission.learner = rule
    rewards = []
    while not obs.done:
        step = mission.step(rule.decide(obs.summary, obs.chained_altitude), 0.0)
        obs = step.observation
        rewards.append(step.reward)
    mission.close()
    stepped = mission.result()
    assert [r.pose for r in stepped.images] == [r.pose for r in flown.images]
    assert stepped.flight.time_s == flown.flight.time_s and len(stepped.descents) == len(flown.descents) > 0
    assert stepped.scores["miou"] == flown.scores["miou"] == pytest.approx(obs.objective)
    assert sum(rewards) == pytest.approx(obs.objective - first)
    with pytest.raises(ValueError, match="done"):
        mission.step(None)
    # an outside policy: continue everywhere but descend at the first stop
    obs = mission.reset()
    h = config.levels.altitudes_m[0]
    step = mission.step(Decision(True, h, {"reason": "test"}))
    assert step.info["descents"] == 1 and step.info["images"] > 2
    mission.close()


def test_an_adaptive_mission_is_warned_of_a_level_the_validation_curve_says_does_not_pay(tmp_path):
    """The weights' per-GSD validation curve dips at 2 cm/px (below 3 cm/px): the mission says so
    at start-up, naming the level; with the shipped curve (rising) it says nothing."""
    import json
    import shutil

    from sim.core.resources import asset_path
    from sim.mission.conductor import Mission

    weights = tmp_path / "w.pt"
    shutil.copy(asset_path("erfnet_weights.pt"), weights)
    meta = json.loads(asset_path("erfnet_weights.json").read_text())
    meta["val_miou_per_gsd_bin"] = {"val": {"1.0": 0.80, "2.0": 0.60, "3.0": 0.65}}
    (tmp_path / "w.json").write_text(json.dumps(meta))
    said = []
    Mission(MissionConfig(strategy="adaptive-field", weights=weights, **STEP_CONFIG), log=said.append)._load()
    warnings = [m for m in said if m.startswith("warning:")]
    assert len(warnings) == 1 and "2 cm/px" in warnings[0] and "3 cm/px" in warnings[0]
    said.clear()
    Mission(MissionConfig(strategy="adaptive-field", **STEP_CONFIG), log=said.append)._load()
    assert not [m for m in said if m.startswith("warning:")]
