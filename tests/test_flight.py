"""Flying waypoints: take-off, tracking over a small lawnmower, captures, hover, guard, telemetry."""
from __future__ import annotations

import dataclasses

import numpy as np
import pybullet as p
import pytest

from sim.core.pose import Pose
from sim.flight.controller import ControllerGains, SE3Controller
from sim.flight.params import default_params
from sim.flight.simulator import FlightDiverged, FlightSim, LegResult
from sim.flight.telemetry import COLUMNS, PHASE_CODES, load_npz

SETTLE_MARGIN_S = 1.5  # documented bound on flown_s - ruckig_duration_s


@pytest.fixture(scope="module")
def mission():
    """Take-off plus a 3 x 2 lawnmower 5 m apart at 8 m, with hovers, telemetry at 60 Hz."""
    sim = FlightSim(home=(-2.0, -1.0), telemetry_rate_hz=60.0)
    results = []
    for wp in [Pose(0.0, 0.0, 8.0), Pose(5.0, 0.0, 8.0), Pose(10.0, 0.0, 8.0),
               Pose(10.0, 5.0, 8.0), Pose(5.0, 5.0, 8.0), Pose(0.0, 5.0, 8.0)]:
        results.append(sim.fly_to(wp))
        sim.hover(0.5, "segmentation")
        sim.hover(0.25, "planning")
    yield sim, results
    sim.close()


def test_takeoff_is_flown_from_the_ground(mission):
    sim, results = mission
    first = results[0]
    assert first.takeoff and not any(r.takeoff for r in results[1:])
    assert first.start.z == pytest.approx(default_params().landing_gear_height_m, abs=1e-3)
    assert (first.start.x, first.start.y) == pytest.approx((-2.0, -1.0), abs=1e-6)
    arr = sim.telemetry.arrays()
    assert arr["position"][0, 2] == pytest.approx(default_params().landing_gear_height_m, abs=1e-3)
    # vertical climb first, then the level leg: the distance is the sum of both
    assert first.distance_m == pytest.approx((8.0 - first.start.z) + np.hypot(2.0, 1.0))


def test_lawnmower_tracking_and_captures(mission):
    sim, results = mission
    stats = sim.telemetry.tracking_stats("flight")
    assert stats["samples"] > 500
    assert stats["median_m"] < 0.05
    assert sim.max_tracking_error_m < 0.25  # every physics step, not just the samples
    for r in results:
        assert isinstance(r, LegResult)
        assert r.ruckig_duration_s <= r.flown_s <= r.ruckig_duration_s + SETTLE_MARGIN_S
        assert r.capture_speed_mps < sim.speed_tolerance_mps
        assert r.capture_error_m < sim.position_tolerance_m
        assert r.analytic_s > 0 and r.distance_m > 0
    x, y, z, yaw = sim.pose().position + (sim.pose().yaw,)
    last = results[-1].target
    assert np.hypot(x - last.x, y - last.y) < 0.1 and abs(z - last.z) < 0.1 and abs(yaw) < 0.05


def test_mission_clock_is_split_into_flight_and_hovers(mission):
    sim, results = mission
    n = len(results)
    assert sim.hover_s["segmentation"] == pytest.approx(0.5 * n, abs=1e-9)
    assert sim.hover_s["planning"] == pytest.approx(0.25 * n, abs=1e-9)
    assert sim.flight_s == pytest.approx(sum(r.flown_s for r in results))
    assert sim.time_s == pytest.approx(sim.flight_s + sum(sim.hover_s.values()))
    assert sim.physics_steps == round(sim.time_s * 240)


def test_hover_holds_altitude_within_2cm():
    sim = FlightSim(telemetry_rate_hz=240.0)
    try:
        sim.fly_to(Pose(0.0, 0.0, 6.0))
        sim.hover(1.0, "planning")  # settle
        sim.hover(3.0, "segmentation")
        arr = sim.telemetry.arrays()
        held = arr["phase"] == PHASE_CODES["segmentation"]
        assert held.sum() >= 700
        assert np.abs(arr["position"][held, 2] - 6.0).max() < 0.02
        assert np.linalg.norm(arr["velocity"][held], axis=1).max() < 0.05
    finally:
        sim.close()


def test_works_in_a_given_client_and_hover_before_takeoff():
    cid = p.connect(p.DIRECT)
    try:
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
        p.createMultiBody(0.0, plane, physicsClientId=cid)
        sim = FlightSim(client=cid, home=(1.0, 1.0))
        sim.hover(0.5, "planning")  # still on the ground: the clock runs, the motors do not
        assert sim.hover_s["planning"] == pytest.approx(0.5)
        assert sim.pose().z == pytest.approx(default_params().landing_gear_height_m, abs=2e-3)
        r = sim.fly_to(Pose(1.0, 1.0, 3.0, yaw=0.5))
        assert r.takeoff and r.capture_error_m < 0.1
        assert sim.pose().yaw == pytest.approx(0.5, abs=0.05)
        sim.close()  # not its client: stays connected
        assert p.isConnected(cid)
    finally:
        p.disconnect(cid)


def test_guard_trips_on_wrong_sign_gains():
    sim = FlightSim(controller_gains=ControllerGains(k_attitude=-225.0, k_rate=-24.0))
    with pytest.raises(FlightDiverged, match="tilt") as info:
        sim.fly_to(Pose(0.0, 0.0, 5.0))
    assert "60.0 deg" in info.value.reason
    assert len(sim.telemetry) > 0  # what was flown stays available
    assert sim.flight_s == pytest.approx(sim.time_s) and sim.time_s > 0  # and its time is accounted
    with pytest.raises(FlightDiverged, match="already diverged"):
        sim.fly_to(Pose(0.0, 0.0, 5.0))
    sim.close()


def test_guard_trips_on_swapped_rotors():
    params = default_params()
    swapped = dataclasses.replace(params, rotor_angles_deg=(135.0, -45.0, -135.0, 45.0))  # front <-> rear
    sim = FlightSim()
    sim.fly_to(Pose(0.0, 0.0, 4.0))
    sim.controller = SE3Controller(swapped)  # the controller believes the wrong layout
    with pytest.raises(FlightDiverged) as info:
        sim.fly_to(Pose(5.0, 0.0, 4.0))
    assert any(word in info.value.reason for word in ("tilt", "tracking error", "altitude"))
    sim.close()


def test_guard_trips_on_unplanned_low_altitude():
    sim = FlightSim()
    sim.fly_to(Pose(0.0, 0.0, 1.0))

    class MotorsOff(SE3Controller):
        def compute(self, *args):
            out = args[-1]
            out[:] = [0.0, 0.0, 0.0, 0.0]

    sim.controller = MotorsOff(sim.params)
    with pytest.raises(FlightDiverged, match="altitude"):
        sim.hover(3.0, "segmentation")
    sim.close()


def test_guard_trips_on_tracking_error():
    """A controller that believes the vehicle weighs 0.6 kg never lifts it: the climb leaves it behind."""
    sim = FlightSim()
    sim.controller = SE3Controller(dataclasses.replace(default_params(), mass_kg=0.6))
    with pytest.raises(FlightDiverged, match="tracking error 2.0"):
        sim.fly_to(Pose(0.0, 0.0, 10.0))
    assert sim.pose().z < 0.3  # on the ground the whole time: the altitude guard was not armed
    sim.close()


def test_bad_arguments():
    sim = FlightSim()
    with pytest.raises(ValueError, match="safety floor"):
        sim.fly_to(Pose(0.0, 0.0, 0.2))
    with pytest.raises(ValueError, match="phase"):
        sim.hover(1.0, "lunch")
    with pytest.raises(ValueError, match="seconds"):
        sim.hover(-1.0, "planning")
    with pytest.raises(ValueError, match="Pose.z"):
        Pose(0.0, 0.0, float("inf"))
    sim.close()
    with pytest.raises(ValueError, match="telemetry"):
        FlightSim(telemetry_rate_hz=0.0)


def test_telemetry_files(mission, tmp_path):
    sim, _ = mission
    npz = sim.telemetry.save_npz(tmp_path / "flight.npz")
    csv = sim.telemetry.save_csv(tmp_path / "flight.csv")
    assert sorted(x.name for x in tmp_path.iterdir()) == ["flight.csv", "flight.npz"]  # no temp files left
    data = load_npz(npz)
    arr = sim.telemetry.arrays()
    for key in ("t", "position", "velocity", "attitude_rpy", "ref_position", "ref_velocity", "thrusts",
                "tracking_error_m", "phase", "leg"):
        np.testing.assert_allclose(data[key], arr[key])
    assert float(data["rate_hz"]) == 60.0
    assert np.allclose(np.diff(arr["t"]), 1.0 / 60.0)
    lines = csv.read_text().splitlines()
    assert lines[0].split(",") == list(COLUMNS) and len(lines) == len(sim.telemetry) + 1
    with pytest.raises(FileNotFoundError, match="no_such_dir"):
        sim.telemetry.save_csv(tmp_path / "no_such_dir" / "x.csv")


def test_sample_hook_sees_every_telemetry_sample():
    sim = FlightSim(telemetry_rate_hz=20.0)
    seen = []
    sim.sample_hook = lambda t, pos, quat: seen.append((t, pos[2], len(quat)))
    sim.fly_to(Pose(0.0, 0.0, 2.0))
    sim.hover(0.5, "planning")
    assert len(seen) == len(sim.telemetry) > 10
    np.testing.assert_allclose([s[0] for s in seen], sim.telemetry.arrays()["t"])
    assert all(s[2] == 4 for s in seen)
    sim.close()


def test_telemetry_rate_falls_on_physics_steps_and_attitude_matches_pybullet():
    from sim.flight.telemetry import Telemetry, euler_from_quaternion

    sim = FlightSim(telemetry_rate_hz=50.0)  # 240 / 50 = 4.8 -> every 5 steps = 48 Hz
    assert sim.telemetry.rate_hz == pytest.approx(48.0)
    sim.close()
    q = p.getQuaternionFromEuler((0.2, -0.3, 2.5))
    assert euler_from_quaternion(*q) == pytest.approx(p.getEulerFromQuaternion(q), abs=1e-9)
    tel = Telemetry(10.0)
    assert len(tel) == 0 and tel.arrays()["thrusts"].shape == (0, 4)
    tel.record(0.5, (1, 2, 3), q, (0, 0, 1), (1, 2, 3.1), (0, 0, 0), (1, 2, 3, 4), 0.1, PHASE_CODES["planning"], 7)
    arr = tel.arrays()
    assert arr["position"].tolist() == [[1.0, 2.0, 3.0]] and arr["leg"].tolist() == [7]
    assert arr["attitude_rpy"][0] == pytest.approx([0.2, -0.3, 2.5])
    assert tel.tracking_stats("planning")["max_m"] == pytest.approx(0.1)
    assert tel.tracking_stats("flight")["samples"] == 0
