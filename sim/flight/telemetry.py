"""Flight telemetry: fixed-rate samples of state, reference, rotor thrusts and tracking error.

Samples are appended to a flat array.array of doubles (cheap inside the physics loop, 264 bytes
a sample, so an hour at 20 Hz is about 19 MB) and turned into numpy arrays on demand.  Files are
written atomically (temporary file in the same folder, then os.replace) so a crash never leaves a
half-written log.

The columns after "leg" (appended, so the earlier ones keep their positions) record the fault
injection: the wind velocity at the vehicle (world frame, m/s; sim/flight/wind.py) and the error of
what the controller saw, sensed minus true (position m, velocity m/s, attitude deg;
sim/flight/sensors.py); all zero without a wind model or sensor noise.
"""
from __future__ import annotations

import math
from array import array
from pathlib import Path

import numpy as np

from sim.core.io import atomic_path

PHASES = ("flight", "segmentation", "planning", "ground")
PHASE_CODES = {name: i for i, name in enumerate(PHASES)}

# Column layout of one sample row (and of the CSV header).
COLUMNS = (
    "t", "x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw",
    "ref_x", "ref_y", "ref_z", "ref_vx", "ref_vy", "ref_vz",
    "thrust_0", "thrust_1", "thrust_2", "thrust_3", "tracking_error_m", "phase", "leg",
    "wind_x", "wind_y", "wind_z",
    "sensed_err_x", "sensed_err_y", "sensed_err_z", "sensed_err_vx", "sensed_err_vy", "sensed_err_vz",
    "sensed_err_attitude_deg",
)
# Named array groups: name -> slice of COLUMNS.
GROUPS = {
    "t": slice(0, 1), "position": slice(1, 4), "velocity": slice(4, 7), "attitude_rpy": slice(7, 10),
    "ref_position": slice(10, 13), "ref_velocity": slice(13, 16), "thrusts": slice(16, 20),
    "tracking_error_m": slice(20, 21), "phase": slice(21, 22), "leg": slice(22, 23),
    "wind": slice(23, 26), "sensed_position_error": slice(26, 29), "sensed_velocity_error": slice(29, 32),
    "sensed_attitude_error_deg": slice(32, 33),
}
INTEGER_COLUMNS = ("phase", "leg")
_NO_WIND = (0.0, 0.0, 0.0)
_NO_SENSOR_ERROR = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def euler_from_quaternion(qx: float, qy: float, qz: float, qw: float) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians, ZYX convention (PyBullet's getEulerFromQuaternion)."""
    roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    s = 2.0 * (qw * qy - qz * qx)
    pitch = math.asin(1.0 if s > 1.0 else (-1.0 if s < -1.0 else s))
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return roll, pitch, yaw


class Telemetry:
    """Recorder at `rate_hz` of simulation time (the flight loop decides when to sample)."""

    def __init__(self, rate_hz: float = 20.0) -> None:
        if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"telemetry rate_hz must be a finite number > 0, got {rate_hz!r}")
        self.rate_hz = float(rate_hz)
        self._data = array("d")
        self._extend = self._data.extend

    def __len__(self) -> int:
        return len(self._data) // len(COLUMNS)

    def record(self, t: float, pos, quat, vel, ref_pos, ref_vel, thrusts, error_m: float, phase: int,
               leg: int, wind=_NO_WIND, sensed_error=_NO_SENSOR_ERROR) -> None:
        """Append one sample; quat is xyzw, phase a PHASE_CODES value, leg the leg index (-1: none);
        wind (3, world m/s) and sensed_error (dx, dy, dz, dvx, dvy, dvz, attitude deg) default to zero."""
        roll, pitch, yaw = euler_from_quaternion(quat[0], quat[1], quat[2], quat[3])
        self._extend((t, pos[0], pos[1], pos[2], vel[0], vel[1], vel[2], roll, pitch, yaw,
                          ref_pos[0], ref_pos[1], ref_pos[2], ref_vel[0], ref_vel[1], ref_vel[2],
                          thrusts[0], thrusts[1], thrusts[2], thrusts[3], error_m, phase, leg,
                          wind[0], wind[1], wind[2]) + tuple(sensed_error))

    def table(self) -> np.ndarray:
        """All samples as an N x len(COLUMNS) float array."""
        return np.frombuffer(self._data, dtype=np.float64).reshape(-1, len(COLUMNS)).copy()

    def arrays(self) -> dict[str, np.ndarray]:
        """Named arrays: t (N), position/velocity/attitude_rpy/ref_position/ref_velocity (N x 3),
        thrusts (N x 4), tracking_error_m (N), phase and leg (N, int), wind, sensed_position_error,
        sensed_velocity_error (N x 3), sensed_attitude_error_deg (N)."""
        tab = self.table()
        out = {}
        for name, sl in GROUPS.items():
            col = tab[:, sl]
            if sl.stop - sl.start == 1:
                col = col[:, 0]
            if name in INTEGER_COLUMNS:
                col = col.astype(np.int64)
            out[name] = col
        return out

    def tracking_stats(self, phase: str | None = "flight") -> dict[str, float]:
        """Median, 95th percentile and maximum tracking error (m) over samples of `phase` (None: all)."""
        arr = self.arrays()
        err = arr["tracking_error_m"]
        if phase is not None:
            if phase not in PHASE_CODES:
                raise ValueError(f"phase must be one of {PHASES} or None, got {phase!r}")
            err = err[arr["phase"] == PHASE_CODES[phase]]
        if err.size == 0:
            return {"samples": 0, "median_m": float("nan"), "p95_m": float("nan"), "max_m": float("nan")}
        return {"samples": int(err.size), "median_m": float(np.median(err)),
                "p95_m": float(np.percentile(err, 95)), "max_m": float(err.max())}

    def save_npz(self, path: str | Path) -> Path:
        """Write the named arrays (plus rate_hz and the phase names) to `path` atomically."""
        arrays = self.arrays()
        arrays["rate_hz"] = np.array(self.rate_hz)
        arrays["phase_names"] = np.array(PHASES)
        with atomic_path(_existing_folder(path)) as tmp:
            np.savez(tmp, **arrays)
        return Path(path)

    def save_csv(self, path: str | Path) -> Path:
        """Write one row per sample with a header of COLUMNS, atomically."""
        tab = self.table()
        fmt = ["%.6f"] + ["%d" if name in INTEGER_COLUMNS else "%.6g" for name in COLUMNS[1:]]
        with atomic_path(_existing_folder(path)) as tmp:
            np.savetxt(tmp, tab, fmt=fmt, delimiter=",", header=",".join(COLUMNS), comments="")
        return Path(path)


def load_npz(path: str | Path) -> dict[str, np.ndarray]:
    """Read a file written by Telemetry.save_npz."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"telemetry file not found: {path}")
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def _existing_folder(path: str | Path) -> Path:
    """`path`, refusing a folder that does not exist (a typo must not scatter telemetry around)."""
    path = Path(path)
    if not path.parent.is_dir():
        raise FileNotFoundError(f"folder for telemetry file does not exist: {path.parent}")
    return path
