"""Vehicle profiles: each shipped one loads and flies; limits as documented; asymmetric climb and descent."""
from __future__ import annotations

import json

import pytest

from sim.core.pose import Pose
from sim.flight.profiles import PROFILES, load_profile
from sim.flight.simulator import FlightSim
from sim.flight.trajectory import Leg, TrajectoryLimits


@pytest.mark.parametrize("name", PROFILES)
def test_shipped_profiles_load_and_fly(name):
    profile = load_profile(name)
    assert profile.name == name and profile.source
    sim = FlightSim(params=profile.params, limits=profile.limits, home=(0.0, 0.0))
    try:
        for wp in (Pose(0.0, 0.0, 16.5), Pose(14.4, 0.0, 16.5), Pose(14.4, 0.0, 5.5)):
            leg = sim.fly_to(wp)
            assert leg.capture_error_m <= 0.1 and leg.capture_speed_mps <= 0.1
    finally:
        sim.close()


def test_m210_climbs_faster_than_it_descends_as_dji_specifies():
    m210 = load_profile("m210").limits
    assert (m210.v_vertical_mps, m210.v_descent_mps) == (5.0, 3.0)
    up = Leg((0.0, 0.0, 5.5), (0.0, 0.0, 16.5), limits=m210)
    down = Leg((0.0, 0.0, 16.5), (0.0, 0.0, 5.5), limits=m210)
    assert down.duration_s > up.duration_s
    symmetric = TrajectoryLimits()
    assert Leg((0, 0, 5.5), (0, 0, 16.5), limits=symmetric).duration_s == pytest.approx(
        Leg((0, 0, 16.5), (0, 0, 5.5), limits=symmetric).duration_s)
    paper = load_profile("paper-kinematics").limits
    assert paper.v_horizontal_mps == paper.v_vertical_mps == paper.v_descent_mps == paper.a_max_mps2 == 2.0


def test_bad_profiles_name_the_file_and_key(tmp_path):
    with pytest.raises(ValueError, match="unknown vehicle 'zeppelin'"):
        load_profile("zeppelin")
    raw = json.loads(load_profile("quadrotor").path.read_text())
    raw["params"] = str(load_profile("quadrotor").path.parent / "quadrotor.json")
    del raw["limits"]["j_max_mps3"]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(raw))
    with pytest.raises(ValueError, match="limits must give exactly"):
        load_profile(bad)
    raw["limits"]["j_max_mps3"] = {"value": -1}
    bad.write_text(json.dumps(raw))
    with pytest.raises(ValueError, match="limits.j_max_mps3"):
        load_profile(bad)
