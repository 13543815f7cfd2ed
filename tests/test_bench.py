"""The stage benchmarks run on tiny inputs and report the keys the README quotes."""
from __future__ import annotations

import pytest

from sim.bench.decision import bench_decision
from sim.bench.flight import bench_flight


def test_bench_flight_reports_numbers():
    out = bench_flight(columns=2, rows=1, altitude_m=5.0, floor_steps=500)
    assert out["waypoints"] == 2 and out["physics_steps"] > 1000
    assert out["physics_steps_per_s"] > 0 and out["flight_rtf"] > 0
    assert out["sim_s"] == pytest.approx(out["physics_steps"] / 240.0)
    assert out["physics_floor_steps_per_s"] > 0 and out["physics_io_floor_steps_per_s"] > 0


def test_bench_decision_reports_numbers():
    out = bench_decision(n_points=30, repeats=1)
    assert out["gp_points"] == 30
    assert all(out[k] > 0 for k in ("fit_cold_ms", "fit_warm_ms", "rule_fit_ms", "decide_ms"))


def test_bench_says_which_machine_it_measured(capsys):
    import json

    from sim.cli.bench import main

    assert main(["--only", "decision"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert isinstance(out["cpu_model"], str) and out["cpu_model"]
    assert set(out["cpu_flags"]) <= {"amx_bf16", "avx512_bf16", "avx512_vnni", "avx512f", "avx2"}
    assert isinstance(out["threads"], int) and out["threads"] >= 1
