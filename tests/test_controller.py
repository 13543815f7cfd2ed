"""SE(3) controller and the saturating mixer, closed loop on the PyBullet vehicle."""
from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from sim.flight.controller import ControllerGains, Mixer, SE3Controller, allocation_matrix
from sim.flight.params import default_params
from sim.flight.vehicle import PHYSICS_DT_S, Quadrotor

PARAMS = default_params()
PD = ControllerGains(k_integral=0.0)  # the proportional-derivative loop alone, on raw steps


@pytest.fixture()
def world():
    cid = p.connect(p.DIRECT)
    p.setTimeStep(PHYSICS_DT_S, physicsClientId=cid)
    p.setGravity(0, 0, -PARAMS.gravity_mps2, physicsClientId=cid)
    yield cid
    p.disconnect(cid)


def _wrench(f):
    return allocation_matrix(PARAMS) @ np.asarray(f)


def test_mixer_is_exact_inside_the_thrust_range():
    mixer = Mixer(PARAMS)
    out = [0.0] * 4
    request = (PARAMS.weight_n, 0.3, -0.2, 0.05)
    mixer.mix(*request, out)
    assert _wrench(out) == pytest.approx(request, abs=1e-12)
    assert mixer.saturated_steps == 0


def test_mixer_gives_up_yaw_first_and_keeps_rotors_in_range():
    mixer = Mixer(PARAMS)
    out = [0.0] * 4
    hi = PARAMS.rotor_thrust_max_n
    # Near-full collective with a big yaw request: thrust and roll/pitch kept, yaw scaled down.
    request = (3.6 * hi, 0.2, 0.1, 2.0)
    mixer.mix(*request, out)
    w = _wrench(out)
    assert all(PARAMS.rotor_thrust_min_n - 1e-9 <= f <= hi + 1e-9 for f in out)
    assert w[:3] == pytest.approx(request[:3], abs=1e-9)
    assert 0.0 <= w[3] < request[3]
    # Roll request wider than the thrust range: everything within bounds, roll sign kept.
    mixer.mix(PARAMS.weight_n, 50.0, 0.0, 0.0, out)
    assert all(PARAMS.rotor_thrust_min_n - 1e-9 <= f <= hi + 1e-9 for f in out)
    assert _wrench(out)[1] > 0.0
    # Roll that fits only after shifting the collective: roll exact, collective reduced.
    mixer.mix(3.9 * hi, 1.0, 0.0, 0.0, out)
    w = _wrench(out)
    assert w[1] == pytest.approx(1.0) and w[0] < 3.9 * hi
    assert mixer.saturated_steps == 3


def _fly(cid, ref_pos, start, seconds, gains=None, tilt_xy=(0.0, 0.0)):
    q = Quadrotor(cid, PARAMS)
    q.reset(start)
    quat0 = p.getQuaternionFromEuler((tilt_xy[0], tilt_xy[1], 0.0))
    p.resetBasePositionAndOrientation(q.body, start, quat0, physicsClientId=cid)
    q.thrusts[:] = [PARAMS.weight_n / 4] * 4
    ctl = SE3Controller(PARAMS, gains)
    cmd = [0.0] * 4
    zero = (0.0, 0.0, 0.0)
    trace = []
    for _ in range(int(seconds / PHYSICS_DT_S)):
        pos, quat, vel, omega = q.read_state()
        trace.append(pos)
        ctl.compute(pos, quat, vel, omega, ref_pos, zero, zero, zero, 0.0, 0.0, cmd)
        q.apply(cmd, quat, vel)
        p.stepSimulation(physicsClientId=cid)
    return np.array(trace)


def test_hover_holds_altitude_within_2cm_after_settling(world):
    # Start 0.3 m off, tilted 10 degrees: after 3 s it must hold within 2 cm.
    trace = _fly(world, (0.0, 0.0, 10.0), (0.3, -0.2, 9.8), 6.0, gains=PD, tilt_xy=(math.radians(10), 0.0))
    settled = trace[int(3.0 / PHYSICS_DT_S):]
    assert np.abs(settled[:, 2] - 10.0).max() < 0.02
    assert np.linalg.norm(settled[:, :2], axis=1).max() < 0.02


@pytest.mark.parametrize("axis", [0, 2])
def test_5m_step_overshoot_below_10_percent(world, axis):
    target = [0.0, 0.0, 10.0]
    target[axis] += 5.0
    trace = _fly(world, tuple(target), (0.0, 0.0, 10.0), 6.0, gains=PD)
    travel = trace[:, axis] - (10.0 if axis == 2 else 0.0)
    overshoot = (travel.max() - 5.0) / 5.0
    assert overshoot < 0.10
    assert abs(travel[-1] - 5.0) < 0.05  # and it does get there


def test_the_default_integral_holds_a_hover_and_a_step_within_bounds(world):
    """With the position integral (the default) the same hover settles within 6 cm after 3 s and
    within 2 cm after 6 s, and the step overshoots less than 15 %: slower than the PD loop alone on
    raw steps, which missions never command (their references are Ruckig trajectories)."""
    trace = _fly(world, (0.0, 0.0, 10.0), (0.3, -0.2, 9.8), 9.0, tilt_xy=(math.radians(10), 0.0))
    assert np.abs(trace[int(3.0 / PHYSICS_DT_S):, 2] - 10.0).max() < 0.06
    assert np.abs(trace[int(6.0 / PHYSICS_DT_S):, 2] - 10.0).max() < 0.02
    step = _fly(world, (5.0, 0.0, 10.0), (0.0, 0.0, 10.0), 8.0)[:, 0]
    assert (step.max() - 5.0) / 5.0 < 0.15 and abs(step[-1] - 5.0) < 0.05


def test_wrong_sign_gains_do_not_hold(world):
    """Sanity check that the hover test can fail: an unstable attitude loop flips the vehicle."""
    gains = ControllerGains(k_attitude=-225.0)
    trace = _fly(world, (0.0, 0.0, 10.0), (0.0, 0.0, 10.0), 1.5, gains=gains, tilt_xy=(0.01, 0.0))
    assert np.abs(trace[:, 2] - 10.0).max() > 0.02 or np.linalg.norm(trace[:, :2], axis=1).max() > 0.02


def test_bad_gains_are_rejected():
    with pytest.raises(ValueError, match="max_tilt_deg"):
        ControllerGains(max_tilt_deg=95.0)
    with pytest.raises(ValueError, match="k_position"):
        ControllerGains(k_position=float("nan"))
