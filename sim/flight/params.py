"""The vehicle's physical parameters, read from a documented file (assets/quadrotor.json and the
profiles' files): plain data, without PyBullet, so a mission's inputs can be checked before the
physics loads."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from sim.core.io import read_json_object
from sim.core.resources import assets_dir

DEFAULT_PARAMS_PATH = assets_dir() / "quadrotor.json"


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of the quadrotor (see assets/quadrotor.json for units and sources)."""

    mass_kg: float = 2.0
    arm_length_m: float = 0.25
    rotor_height_m: float = 0.05
    inertia_kg_m2: tuple[float, float, float] = (0.0225, 0.0225, 0.038)
    rotor_thrust_coefficient: float = 1.42e-5
    rotor_drag_coefficient: float = 2.36e-7
    rotor_speed_max_rad_s: float = 831.0
    rotor_thrust_min_n: float = 0.0
    motor_time_constant_s: float = 0.03
    rotor_spin: tuple[int, int, int, int] = (1, 1, -1, -1)
    rotor_angles_deg: tuple[float, float, float, float] = (-45.0, 135.0, 45.0, -135.0)
    linear_drag_n_per_mps: tuple[float, float, float] = (0.5, 0.5, 0.3)
    landing_gear_height_m: float = 0.12
    gravity_mps2: float = 9.81

    def __post_init__(self) -> None:
        for name in ("mass_kg", "arm_length_m", "rotor_thrust_coefficient", "rotor_drag_coefficient",
                     "rotor_speed_max_rad_s", "motor_time_constant_s", "landing_gear_height_m", "gravity_mps2"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"VehicleParams.{name} must be a finite number > 0, got {value!r}")
        if len(self.inertia_kg_m2) != 3 or any(not (v > 0) for v in self.inertia_kg_m2):
            raise ValueError(f"VehicleParams.inertia_kg_m2 must be 3 positive values, got {self.inertia_kg_m2!r}")
        if len(self.rotor_spin) != 4 or any(s not in (1, -1) for s in self.rotor_spin) or sum(self.rotor_spin) != 0:
            raise ValueError(f"VehicleParams.rotor_spin must be four of +1/-1 summing to 0, got {self.rotor_spin!r}")
        if len(self.rotor_angles_deg) != 4:
            raise ValueError(f"VehicleParams.rotor_angles_deg must have 4 angles, got {self.rotor_angles_deg!r}")
        if len(self.linear_drag_n_per_mps) != 3 or any(v < 0 for v in self.linear_drag_n_per_mps):
            raise ValueError(
                f"VehicleParams.linear_drag_n_per_mps must be 3 values >= 0, got {self.linear_drag_n_per_mps!r}")
        if not (0.0 <= self.rotor_thrust_min_n < self.rotor_thrust_max_n):
            raise ValueError(
                f"VehicleParams.rotor_thrust_min_n must be in [0, max thrust {self.rotor_thrust_max_n:.2f} N), "
                f"got {self.rotor_thrust_min_n!r}")
        if self.thrust_to_weight <= 1.0:
            raise ValueError(f"VehicleParams: thrust-to-weight {self.thrust_to_weight:.2f} <= 1, the vehicle cannot hover")

    @property
    def rotor_thrust_max_n(self) -> float:
        """Saturation thrust of one rotor: k_f * omega_max^2."""
        return self.rotor_thrust_coefficient * self.rotor_speed_max_rad_s ** 2

    @property
    def drag_to_thrust_m(self) -> float:
        """k_m / k_f: rotor reaction torque per newton of thrust."""
        return self.rotor_drag_coefficient / self.rotor_thrust_coefficient

    @property
    def weight_n(self) -> float:
        return self.mass_kg * self.gravity_mps2

    @property
    def thrust_to_weight(self) -> float:
        return 4.0 * self.rotor_thrust_max_n / self.weight_n

    @property
    def rotor_positions(self) -> tuple[tuple[float, float, float], ...]:
        """Rotor hub positions in the body frame (x forward, y left, z up), in rotor order."""
        out = []
        for a in self.rotor_angles_deg:
            r = math.radians(a)
            out.append((self.arm_length_m * math.cos(r), self.arm_length_m * math.sin(r), self.rotor_height_m))
        return tuple(out)

    @classmethod
    def from_json(cls, path: str | Path = DEFAULT_PARAMS_PATH) -> "VehicleParams":
        """Load the {name: {value, unit, why}} parameter file; unknown names are an error."""
        path = Path(path)
        raw = read_json_object(path, "vehicle parameter file")
        known = set(cls.__dataclass_fields__)
        kwargs = {}
        for name, entry in raw.items():
            if name.startswith("_"):
                continue
            if name not in known:
                raise ValueError(f"{path}: unknown vehicle parameter {name!r} (expected one of {sorted(known)})")
            if not isinstance(entry, dict) or "value" not in entry:
                raise ValueError(f"{path}: parameter {name!r} must be an object with a 'value', got {entry!r}")
            value = entry["value"]
            kwargs[name] = tuple(value) if isinstance(value, list) else value
        return cls(**kwargs)


def default_params() -> VehicleParams:
    """The parameters in assets/quadrotor.json."""
    return VehicleParams.from_json(DEFAULT_PARAMS_PATH)
