"""Noise on the state the controller sees (the true state still drives physics, guard and capture).

Per world axis i (x, y horizontal, z vertical), every physics step k (dt = 1/240 s):
    b_i[k+1] = a b_i[k] + sigma_b,i sqrt(1 - a^2) n,   a = exp(-dt / tau_b)   position bias, first-order
                                                                             Gauss-Markov, stationary
                                                                             from the start
    p_sensed = p + b + sigma_p n                                             white part
    v_sensed = v + sigma_v n
    q_sensed = q (x) dq(delta),  delta = sigma_att n (body-frame rotation vector, rad)
with independent standard normals n from numpy.random.default_rng(seed), drawn in fixed blocks.

SensorNoise.rtk() is an RTK-GNSS-aided estimate of the order of the u-blox ZED-F9P datasheet
(RTK 0.01 m + 1 ppm CEP horizontal, velocity 0.05 m/s): horizontal white 0.01 m plus a 0.01 m bias
wandering with a 60 s time constant (together 1.4 cm per axis, CEP about 1.7 cm), vertical twice
that; velocity 0.03 m/s horizontal and 0.05 m/s vertical, white.  The white parts are drawn at
the full 240 Hz, which is the pessimistic end (a fused estimate is smoother); the position loop
filters them and the slow bias is what actually moves the vehicle.  Attitude noise is off in the
preset (an autopilot's attitude is good to a few tenths of a degree; set attitude_sigma_deg).

The noise is an offset of the controller's input only: the flight guard (tilt, altitude floor,
tracking error) and the capture check ("reached" = within 0.1 m and below 0.1 m/s) use the TRUE
state, because the camera is where the vehicle really is.  A position bias larger than the capture
tolerance therefore makes waypoints unreachable and ends the flight at the settle timeout, which
is what would happen to the image's georeference in reality.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_BLOCK = 4096


def _pair(name: str, value) -> tuple[float, float]:
    if isinstance(value, (int, float)):
        value = (value, value)
    if len(value) != 2 or not all(isinstance(v, (int, float)) and math.isfinite(v) and v >= 0 for v in value):
        raise ValueError(f"SensorNoise.{name} must be (horizontal, vertical) finite numbers >= 0, got {value!r}")
    return float(value[0]), float(value[1])


@dataclass(frozen=True)
class SensorNoise:
    """1-sigma noise of the controller's position / velocity / attitude input (see module docstring)."""

    position_sigma_m: tuple[float, float] = (0.0, 0.0)       # white, per axis (horizontal, vertical)
    position_bias_sigma_m: tuple[float, float] = (0.0, 0.0)  # Gauss-Markov bias, stationary 1-sigma
    position_bias_time_s: float = 60.0                        # bias correlation time
    velocity_sigma_mps: tuple[float, float] = (0.0, 0.0)     # white, per axis (horizontal, vertical)
    attitude_sigma_deg: float = 0.0                           # white, per body axis
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("position_sigma_m", "position_bias_sigma_m", "velocity_sigma_mps"):
            object.__setattr__(self, name, _pair(name, getattr(self, name)))
        t = self.position_bias_time_s
        if not (isinstance(t, (int, float)) and math.isfinite(t) and t > 0):
            raise ValueError(f"SensorNoise.position_bias_time_s must be a finite number > 0, got {t!r}")
        a = self.attitude_sigma_deg
        if not (isinstance(a, (int, float)) and math.isfinite(a) and 0 <= a < 30):
            raise ValueError(f"SensorNoise.attitude_sigma_deg must be in [0, 30), got {a!r}")
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool) or self.seed < 0:
            raise ValueError(f"SensorNoise.seed must be an integer >= 0, got {self.seed!r}")

    @classmethod
    def rtk(cls, seed: int = 0) -> "SensorNoise":
        """RTK-GNSS-like preset (module docstring)."""
        return cls(position_sigma_m=(0.01, 0.02), position_bias_sigma_m=(0.01, 0.02), position_bias_time_s=60.0,
                   velocity_sigma_mps=(0.03, 0.05), attitude_sigma_deg=0.0, seed=seed)


class PoseSensor:
    """The noise process of one flight: measure() once per physics step."""

    def __init__(self, noise: SensorNoise, dt_s: float) -> None:
        if not isinstance(noise, SensorNoise):
            raise ValueError(f"PoseSensor expects SensorNoise, got {type(noise).__name__}")
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise ValueError(f"PoseSensor dt_s must be > 0, got {dt_s!r}")
        self.noise = noise
        self.dt_s = float(dt_s)
        ph, pv = noise.position_sigma_m
        bh, bv = noise.position_bias_sigma_m
        vh, vv = noise.velocity_sigma_mps
        self._sp = (ph, ph, pv)
        self._sb = (bh, bh, bv)
        self._sv = (vh, vh, vv)
        self._satt = math.radians(noise.attitude_sigma_deg)
        a = math.exp(-self.dt_s / noise.position_bias_time_s)
        self._ba = a
        self._bb = math.sqrt(1.0 - a * a)
        self._bias_on = bh > 0.0 or bv > 0.0
        self._att_on = self._satt > 0.0
        self._per_step = 6 + (3 if self._bias_on else 0) + (3 if self._att_on else 0)
        self._rng = np.random.default_rng(int(noise.seed))
        init = self._rng.standard_normal(3)
        self.bias = [float(s * n) for s, n in zip(self._sb, init)] if self._bias_on else [0.0, 0.0, 0.0]
        self._normals: list[float] = []
        self._i = 0
        # sensed - true of the last measure(): dx, dy, dz, dvx, dvy, dvz, attitude error (deg)
        self.error = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def measure(self, pos, vel, quat):
        """(position, velocity, quaternion xyzw) as the controller sees them this step."""
        i = self._i
        n = self._normals
        if i + self._per_step > len(n):
            n = self._normals = self._rng.standard_normal(_BLOCK * self._per_step).tolist()
            i = 0
        sp, sv = self._sp, self._sv
        b = self.bias
        if self._bias_on:
            a, c = self._ba, self._bb
            sb = self._sb
            b[0] = a * b[0] + c * sb[0] * n[i]
            b[1] = a * b[1] + c * sb[1] * n[i + 1]
            b[2] = a * b[2] + c * sb[2] * n[i + 2]
            i += 3
        ex = b[0] + sp[0] * n[i]
        ey = b[1] + sp[1] * n[i + 1]
        ez = b[2] + sp[2] * n[i + 2]
        # 0.0 + ...: a zero sigma gives +0.0, never -0.0, so zero noise leaves every logged bit as without it
        evx, evy, evz = 0.0 + sv[0] * n[i + 3], 0.0 + sv[1] * n[i + 4], 0.0 + sv[2] * n[i + 5]
        i += 6
        spos = (pos[0] + ex, pos[1] + ey, pos[2] + ez)
        svel = (vel[0] + evx, vel[1] + evy, vel[2] + evz)
        att = 0.0
        squat = quat
        if self._att_on:
            s = self._satt
            dx, dy, dz = 0.5 * s * n[i], 0.5 * s * n[i + 1], 0.5 * s * n[i + 2]
            i += 3
            k = 1.0 / math.sqrt(1.0 + dx * dx + dy * dy + dz * dz)
            dx, dy, dz, dw = dx * k, dy * k, dz * k, k
            qx, qy, qz, qw = quat
            squat = (qw * dx + qx * dw + qy * dz - qz * dy,
                     qw * dy - qx * dz + qy * dw + qz * dx,
                     qw * dz + qx * dy - qy * dx + qz * dw,
                     qw * dw - qx * dx - qy * dy - qz * dz)
            att = math.degrees(2.0 * math.asin(min(1.0, math.sqrt(dx * dx + dy * dy + dz * dz))))
        self._i = i
        self.error = (ex, ey, ez, evx, evy, evz, att)
        return spos, svel, squat
