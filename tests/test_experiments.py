"""Experiment protocols: parsing, expansion, resume, a failed run, the in-process fallback, outputs."""
from __future__ import annotations

import json

import pytest

from sim.experiments import runner
from sim.cli.experiments import main
from sim.core.resources import reference_fields_dir
from sim.experiments.protocol import builtin_protocols, get_protocol, load_protocol, protocol_from_dict
from sim.experiments.summary import Point, curve_at, margin

TINY = {"pairs": [{"test": "synthetic:3:16x10", "init": "synthetic:4:16x10"}], "strategies": ["lawnmower", "adaptive"],
        "lawnmower_gsd_cm": [3.0], "gsd_levels_cm": [1.0, 2.0, 3.0], "seeds": [0], "compute_time_s": 0.05}


def test_protocol_files_json_and_toml(tmp_path):
    (tmp_path / "p.json").write_text(json.dumps(TINY))
    (tmp_path / "p.toml").write_text(
        'strategies = ["lawnmower", "adaptive"]\nlawnmower_gsd_cm = [3.0]\ngsd_levels_cm = [1.0, 2.0, 3.0]\nseeds = [0, 1]\n'
        'compute_time_s = 0.05\n[[pairs]]\ntest = "synthetic:3:16x10"\ninit = "synthetic:4:16x10"\n'
        '[options.adaptive]\nprice_scale = 0.5\n')
    pj, pt = load_protocol(tmp_path / "p.json"), load_protocol(tmp_path / "p.toml")
    assert pj.name == "p" and pj.seeds == (0,) and pt.seeds == (0, 1)
    runs = pt.runs()
    # calm air, exact state: the lawnmower has nothing random and flies with the first seed only
    assert [(r.name, r.config.seed) for r in runs] == [("lawnmower-3", 0), ("adaptive", 0), ("adaptive", 1)]
    windy = protocol_from_dict({**json.loads((tmp_path / "p.json").read_text()), "seeds": [0, 1], "wind_mps": 3.0}, "w")
    assert [r.name for r in windy.runs()].count("lawnmower-3") == 2
    assert runs[1].config.price_scale == 0.5 and runs[0].config.price_scale == 1.0
    assert runs[0].config.lawnmower_gsd_cm == 3.0 and runs[1].config.lawnmower_gsd_cm is None
    assert runs[1].run_dir == "synthetic_3_16x10/quadrotor/init-synthetic_4_16x10/adaptive/seed0"
    assert get_protocol(str(tmp_path / "p.toml")).name == "p"


@pytest.mark.parametrize("bad, message", [
    ({"pairs": []}, "pairs must be a non-empty list"),
    ({"pairs": [{"test": "a"}]}, "each pair must be"),
    ({**TINY, "strategies": ["spiral"]}, "strategies: unknown strategy 'spiral'"),
    ({**TINY, "seeds": [-1]}, "seeds must be"),
    ({**TINY, "compute_time_s": "measured"}, "compute_time_s must be a fixed number"),
    ({**TINY, "compute_time_s": None}, "compute_time_s must be a fixed number"),
    ({**TINY, "gsd_levels_cm": [0.0]}, "gsd_levels_cm: level 0.0 must be a finite GSD > 0"),
    ({**TINY, "colour": "red"}, "unknown key 'colour'"),
    ({**TINY, "options": {"adaptive": {"speed": 2}}}, "options.adaptive.speed: not a setting"),
])
def test_bad_protocols_name_the_key(bad, message):
    with pytest.raises(ValueError, match=message):
        protocol_from_dict(bad, "test.json")


@pytest.mark.skipif(not (reference_fields_dir() / "weedmap-003" / "field.json").is_file(),
                    reason="WeedMap reference fields not present")
def test_builtin_protocols():
    protos = builtin_protocols()
    weedmap = protos["weedmap"]
    assert [(t.split("/")[-1], i.split("/")[-1]) for t, i in weedmap.pairs] == [("weedmap-003", "weedmap-c"),
                                                                                 ("weedmap-c", "weedmap-003")]
    names = {r.name for r in weedmap.runs()}
    assert {"lawnmower-1", "lawnmower-3", "adaptive", "non-adaptive", "linear"} <= names
    assert all(r.config.compute_time_s == weedmap.compute_time_s > 0 for r in weedmap.runs())
    vehicles = protos["weedmap-vehicles"]
    assert vehicles.pairs == weedmap.pairs and vehicles.vehicles == ("m210", "paper-kinematics")
    assert {r.config.vehicle for r in vehicles.runs()} == {"m210", "paper-kinematics"}
    assert {r.config.objective for r in protos["weedmap-weed"].runs()} == {"weed"}
    assert {r.config.camera for r in protos["weedmap-rededge"].runs()} == {"rededge-m"}


def test_unknown_protocol_names_the_built_ins():
    with pytest.raises(ValueError, match="neither a built-in protocol"):
        get_protocol("nonsense")


def test_curve_is_flat_beyond_its_ends_and_margins_are_signed():
    curve = [Point("lawnmower-3", 3.0, 0.5, 0, 100, 0, 10, 0, 1), Point("lawnmower-1", 1.0, 0.7, 0, 300, 0, 90, 0, 1)]
    assert curve_at(curve, 200) == pytest.approx(0.6)
    assert curve_at(curve, 50) == 0.5 and curve_at(curve, 500) == 0.7
    assert margin(Point("adaptive", None, 0.65, 0, 200, 0, 30, 2, 1), curve) == pytest.approx(0.05)
    assert margin(Point("slow", None, 0.6, 0, 400, 0, 30, 2, 1), curve) == pytest.approx(-0.1)


@pytest.mark.slow
def test_fly_resume_failure_and_outputs(tmp_path, monkeypatch, capsys):
    import numpy as np

    from sim.core.field import Field
    from sim.world.field_io import save_field_folder

    broken = save_field_folder(Field("broken-field", np.full((200, 300, 3), 90, np.uint8), np.zeros((200, 300), np.uint8),
                                     0.01), tmp_path / "broken-field")
    (broken / "labels.png").write_bytes((broken / "labels.png").read_bytes()[:60])  # truncated: fails when loaded
    missing = {**TINY, "pairs": TINY["pairs"] + [{"test": str(tmp_path / "missing-field"), "init": "synthetic:4:16x10"}]}
    (tmp_path / "missing.json").write_text(json.dumps(missing))
    out = tmp_path / "out"
    # a missing field is refused before any run flies, naming the protocol key
    assert main(["--protocol", str(tmp_path / "missing.json"), "--out", str(out), "--no-progress"]) == 2
    assert "pairs[1].test" in capsys.readouterr().err and not (out / "runs.jsonl").exists()
    proto = {**TINY, "pairs": TINY["pairs"] + [{"test": str(broken), "init": "synthetic:4:16x10"}]}
    (tmp_path / "p.json").write_text(json.dumps(proto))
    monkeypatch.setattr(runner, "ray_available", lambda: False)  # --workers 2 without Ray: in this process
    rc = main(["--protocol", str(tmp_path / "p.json"), "--out", str(out), "--workers", "2", "--no-progress"])
    assert rc == 1  # the broken field's runs failed, the others flew
    err = capsys.readouterr().err
    assert "Ray is not installed" in err and "broken-field" in err
    rows = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    assert len(rows) == 4
    done = [r for r in rows if r["status"] == "completed"]
    assert {r["run"] for r in done} == {"lawnmower-3", "adaptive"}
    assert {r["strategy"] for r in done} == {"lawnmower", "adaptive"}  # the strategy, not the run's name
    for r in done:
        for key in ("run", "strategy", "gsd", "test_field", "init_field", "seed", "miou", "miou_interest", "time_s",
                    "images", "descents", "run_dir"):
            assert key in r, key
        assert isinstance(r["time_s"], float) and isinstance(r["descents"], int)
    assert all(r["status"].startswith("failed") for r in rows if r not in done)
    summary = (out / "summary.md").read_text()
    assert "synthetic_3_16x10" in summary and "Failed runs" in summary
    assert (out / "fig_miou_time.png").stat().st_size > 10_000
    stamp = {r["run_dir"]: (out / r["run_dir"].split(str(out) + "/")[1] / "results.json").stat().st_mtime_ns for r in done}
    # rerun: the finished runs are read back, not flown again
    rc = main(["--protocol", str(tmp_path / "p.json"), "--out", str(out), "--no-progress"])
    rows2 = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    assert all(r.get("resumed") for r in rows2 if r["status"] == "completed")
    for run_dir, mtime in stamp.items():
        assert (out / run_dir.split(str(out) + "/")[1] / "results.json").stat().st_mtime_ns == mtime


@pytest.mark.parametrize("seeds", ["-1", "4294967296", "a,b"])
def test_bad_seeds_on_the_command_line_are_refused_before_any_run(tmp_path, seeds, capsys):
    rc = main(["--protocol", "default", "--out", str(tmp_path / "out"), "--seeds", seeds, "--no-progress"])
    assert rc == 2 and "--seeds" in capsys.readouterr().err
    assert not (tmp_path / "out" / "runs.jsonl").exists()
