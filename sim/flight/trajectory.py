"""Reference trajectories: one Ruckig state-to-state leg per pair of consecutive waypoints.

Each leg starts and ends at rest (zero velocity and acceleration), as the method stops at every
waypoint to take its picture.  Ruckig computes the time-optimal jerk-limited profile.

Straight legs with a limit on the speed along the path: Ruckig limits each axis on its own, so
a diagonal with 4 m/s per axis would fly at 5.7 m/s.  With unit direction u = d / |d| each axis
gets limit * |u_i| (velocity, acceleration, jerk) and phase synchronisation (all axes share one
normalised profile) keeps the path a straight line; the path speed is then capped by the
horizontal limit and, through u_z, the vertical speed by the vertical limit:
    V = min(v_horizontal, v_vertical / |u_z|),  v_i = V |u_i|,  a_i = a_max |u_i|,  j_i = j_max |u_i|.
So the acceleration and jerk limits bound the vector along the path, not each axis.

Yaw is a separate one-degree-of-freedom Ruckig profile from the start yaw to the target yaw
(taken the short way round, within +-pi), with its own limits, started with the position leg;
the leg ends when both have ended.  Mapping missions keep yaw constant (0), which makes it a
zero-length profile.

trapezoid_time() is the analytic time the group's own planning code charges per leg
(trapezoidal speed profile, v = a = 2 m/s by default), kept to show what flying adds.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ruckig import InputParameter, Result, Ruckig, Synchronization, Trajectory

_AXIS_EPS_M = 1e-9


@dataclass(frozen=True)
class TrajectoryLimits:
    """Kinematic limits of a leg: path speed (horizontal), climb and descent speed, acceleration,
    jerk, yaw. v_descent_mps None: the same as the climb (v_vertical_mps)."""

    v_horizontal_mps: float = 4.0
    v_vertical_mps: float = 2.0
    a_max_mps2: float = 2.0
    j_max_mps3: float = 4.0
    yaw_rate_radps: float = math.radians(60.0)
    yaw_acc_radps2: float = math.radians(90.0)
    yaw_jerk_radps3: float = math.radians(180.0)
    v_descent_mps: float | None = None

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if name == "v_descent_mps" and value is None:
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"TrajectoryLimits.{name} must be a finite number > 0, got {value!r}")

    def vertical_mps(self, dz: float) -> float:
        """The vertical speed limit of a leg climbing (dz > 0) or descending (dz < 0)."""
        if dz < 0 and self.v_descent_mps is not None:
            return self.v_descent_mps
        return self.v_vertical_mps


def trapezoid_time(distance_m: float, v_max: float = 2.0, a_max: float = 2.0) -> float:
    """Rest-to-rest time of a trapezoidal (or triangular, for short legs) speed profile."""
    if not (math.isfinite(distance_m) and distance_m >= 0):
        raise ValueError(f"distance_m must be a finite number >= 0, got {distance_m!r}")
    if not (v_max > 0 and a_max > 0):
        raise ValueError(f"v_max and a_max must be > 0, got v_max={v_max!r}, a_max={a_max!r}")
    if distance_m <= v_max * v_max / a_max:
        return 2.0 * math.sqrt(distance_m / a_max)
    return distance_m / v_max + v_max / a_max


def wrap_angle(angle: float) -> float:
    """Angle in [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def axis_limits(delta: tuple[float, float, float], limits: TrajectoryLimits
                ) -> tuple[list[float], list[float], list[float]]:
    """Per-axis (velocity, acceleration, jerk) limits that keep the path vector within `limits`.

    Axes that do not move get the full limits (their profile is constant either way; Ruckig
    needs positive limits).
    """
    dist = math.sqrt(sum(d * d for d in delta))
    if dist <= _AXIS_EPS_M:
        return ([limits.v_horizontal_mps] * 2 + [limits.v_vertical_mps], [limits.a_max_mps2] * 3,
                [limits.j_max_mps3] * 3)
    u = [abs(d) / dist for d in delta]
    v_vertical = limits.vertical_mps(delta[2])
    speed = limits.v_horizontal_mps
    if u[2] > 0:
        speed = min(speed, v_vertical / u[2])
    full_v = [limits.v_horizontal_mps, limits.v_horizontal_mps, v_vertical]
    vel, acc, jerk = [], [], []
    for i in range(3):
        if abs(delta[i]) <= _AXIS_EPS_M:
            vel.append(full_v[i])
            acc.append(limits.a_max_mps2)
            jerk.append(limits.j_max_mps3)
        else:
            vel.append(speed * u[i])
            acc.append(limits.a_max_mps2 * u[i])
            jerk.append(limits.j_max_mps3 * u[i])
    return vel, acc, jerk


def _solve(dofs: int, start, target, vmax, amax, jmax, what: str) -> Trajectory:
    inp = InputParameter(dofs)
    inp.current_position = list(start)
    inp.current_velocity = [0.0] * dofs
    inp.current_acceleration = [0.0] * dofs
    inp.target_position = list(target)
    inp.target_velocity = [0.0] * dofs
    inp.target_acceleration = [0.0] * dofs
    inp.max_velocity = list(vmax)
    inp.max_acceleration = list(amax)
    inp.max_jerk = list(jmax)
    inp.synchronization = Synchronization.Phase
    traj = Trajectory(dofs)
    result = Ruckig(dofs).calculate(inp, traj)
    if result not in (Result.Working, Result.Finished):
        raise ValueError(f"Ruckig could not plan the {what} from {list(start)} to {list(target)}: {result}")
    return traj


class Leg:
    """The reference of one waypoint-to-waypoint leg: position (3-DoF Ruckig) and yaw (1-DoF)."""

    def __init__(self, start: tuple[float, float, float], target: tuple[float, float, float],
                 yaw_start: float = 0.0, yaw_target: float = 0.0, limits: TrajectoryLimits | None = None) -> None:
        for name, v in (("start", start), ("target", target)):
            if len(v) != 3 or not all(math.isfinite(c) for c in v):
                raise ValueError(f"Leg {name} must be 3 finite coordinates, got {v!r}")
        self.limits = limits if limits is not None else TrajectoryLimits()
        self.start = tuple(float(c) for c in start)
        delta = [target[i] - start[i] for i in range(3)]
        # Axes that do not move keep their start value exactly (no 1e-12 m profiles).
        self.target = tuple(float(start[i]) if abs(delta[i]) <= _AXIS_EPS_M else float(target[i]) for i in range(3))
        delta = tuple(self.target[i] - self.start[i] for i in range(3))
        self.distance_m = math.sqrt(sum(d * d for d in delta))
        vmax, amax, jmax = axis_limits(delta, self.limits)
        self.axis_velocity_limits = tuple(vmax)
        self.trajectory = _solve(3, self.start, self.target, vmax, amax, jmax, "position leg")
        self.position_duration_s = float(self.trajectory.duration)

        self.yaw_start = float(yaw_start)
        self.yaw_target = self.yaw_start + wrap_angle(float(yaw_target) - self.yaw_start)
        if abs(self.yaw_target - self.yaw_start) > 1e-9:
            lim = self.limits
            self.yaw_trajectory: Trajectory | None = _solve(
                1, [self.yaw_start], [self.yaw_target], [lim.yaw_rate_radps], [lim.yaw_acc_radps2],
                [lim.yaw_jerk_radps3], "yaw profile")
            yaw_duration = float(self.yaw_trajectory.duration)
        else:
            self.yaw_trajectory = None
            self.yaw_target = self.yaw_start
            yaw_duration = 0.0
        self.duration_s = max(self.position_duration_s, yaw_duration)

    def at_time(self, t: float) -> tuple[list[float], list[float], list[float]]:
        """Reference (position, velocity, acceleration) at leg time t; held at the target after the end."""
        if t >= self.position_duration_s:
            return list(self.target), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        return self.trajectory.at_time(max(t, 0.0))

    def yaw_at(self, t: float) -> tuple[float, float]:
        """Reference (yaw, yaw rate) at leg time t."""
        if self.yaw_trajectory is None:
            return self.yaw_start, 0.0
        if t >= self.yaw_trajectory.duration:
            return self.yaw_target, 0.0
        pos, vel, _ = self.yaw_trajectory.at_time(max(t, 0.0))
        return pos[0], vel[0]
