"""Ruckig legs: straight, rest to rest, limits respected along the path; the trapezoid formula."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim.flight.trajectory import Leg, TrajectoryLimits, axis_limits, trapezoid_time, wrap_angle


def _sample(leg: Leg, n: int = 4001):
    ts = np.linspace(0.0, leg.position_duration_s, n)
    pva = [leg.at_time(float(t)) for t in ts]
    pos = np.array([s[0] for s in pva])
    vel = np.array([s[1] for s in pva])
    acc = np.array([s[2] for s in pva])
    return ts, pos, vel, acc


def test_trapezoid_time_values():
    assert trapezoid_time(0.0) == 0.0
    assert trapezoid_time(1.0) == pytest.approx(2.0 * math.sqrt(0.5))  # triangular: never reaches 2 m/s
    assert trapezoid_time(2.0) == pytest.approx(2.0)                   # just reaches v = 2 m/s
    assert trapezoid_time(5.0) == pytest.approx(3.5)                   # 5/2 + 2/2
    assert trapezoid_time(10.0, v_max=4.0, a_max=2.0) == pytest.approx(4.5)
    with pytest.raises(ValueError, match="distance_m"):
        trapezoid_time(-1.0)
    with pytest.raises(ValueError, match="v_max"):
        trapezoid_time(1.0, v_max=0.0)


def test_axis_limits_scale_with_direction_and_cap_vertical():
    lim = TrajectoryLimits()
    v, a, j = axis_limits((3.0, 4.0, 0.0), lim)
    assert v[:2] == pytest.approx([4.0 * 0.6, 4.0 * 0.8]) and a[:2] == pytest.approx([1.2, 1.6])
    assert j[:2] == pytest.approx([2.4, 3.2])
    v, _, _ = axis_limits((1.0, 0.0, 10.0), lim)
    assert v[2] == pytest.approx(2.0)  # the vertical limit binds; path speed is scaled down with it
    assert v[0] == pytest.approx(0.2)


def test_diagonal_leg_is_straight_and_respects_path_limits():
    lim = TrajectoryLimits()
    leg = Leg((0.0, 0.0, 10.0), (30.0, 40.0, 10.0), limits=lim)
    ts, pos, vel, acc = _sample(leg)
    speed = np.linalg.norm(vel, axis=1)
    assert speed.max() <= lim.v_horizontal_mps + 1e-6
    assert speed.max() > 0.99 * lim.v_horizontal_mps  # the limit is actually reached on 50 m
    assert np.linalg.norm(acc, axis=1).max() <= lim.a_max_mps2 + 1e-6
    jerk = np.diff(acc, axis=0) / np.diff(ts)[:, None]
    assert np.linalg.norm(jerk, axis=1).max() <= lim.j_max_mps3 * 1.001
    u = np.array([0.6, 0.8, 0.0])
    off_line = pos - np.outer(pos @ u, u) - np.array([0.0, 0.0, 10.0])
    assert np.abs(off_line).max() < 1e-9
    end = leg.at_time(leg.duration_s)
    assert end[0] == pytest.approx([30.0, 40.0, 10.0]) and end[1] == [0.0, 0.0, 0.0] and end[2] == [0.0, 0.0, 0.0]
    # Jerk limits only add time to the trapezoid with the same v and a.
    assert leg.duration_s >= trapezoid_time(50.0, lim.v_horizontal_mps, lim.a_max_mps2)


def test_climbing_diagonal_respects_vertical_speed():
    lim = TrajectoryLimits()
    leg = Leg((0.0, 0.0, 5.0), (10.0, 0.0, 25.0), limits=lim)
    _, _, vel, _ = _sample(leg)
    assert np.abs(vel[:, 2]).max() <= lim.v_vertical_mps + 1e-6
    assert np.abs(vel[:, 2]).max() > 0.99 * lim.v_vertical_mps
    assert np.linalg.norm(vel, axis=1).max() <= lim.v_horizontal_mps + 1e-6


def test_yaw_takes_the_short_way_and_sets_the_leg_duration():
    leg = Leg((0.0, 0.0, 10.0), (0.5, 0.0, 10.0), yaw_start=3.0, yaw_target=-3.0)
    assert leg.yaw_target == pytest.approx(3.0 + (2 * math.pi - 6.0))
    assert leg.duration_s >= leg.position_duration_s
    yaws = [leg.yaw_at(t)[0] for t in np.linspace(0, leg.duration_s, 200)]
    assert max(yaws) <= leg.yaw_target + 1e-9 and min(yaws) >= 3.0 - 1e-9
    assert wrap_angle(3.5 * math.pi) == pytest.approx(-0.5 * math.pi)


def test_zero_length_leg_and_bad_input():
    leg = Leg((1.0, 2.0, 3.0), (1.0, 2.0, 3.0))
    assert leg.duration_s == 0.0 and leg.at_time(1.0)[0] == [1.0, 2.0, 3.0]
    with pytest.raises(ValueError, match="target"):
        Leg((0.0, 0.0, 1.0), (float("nan"), 0.0, 1.0))
    with pytest.raises(ValueError, match="a_max_mps2"):
        TrajectoryLimits(a_max_mps2=0.0)
