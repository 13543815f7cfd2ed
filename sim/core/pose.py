"""One pose for every stage: a planned stop, a flight target, where the camera was when it shot.

World frame: x east, y north, z up (metres), ground plane z = 0; yaw in radians about z, 0 =
body x (and image right) along east.  The camera sits on a nadir gimbal at the body origin, so
the vehicle's pose is the camera's pose.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass


@dataclass(frozen=True)
class Pose:
    """Position (m, world frame) and yaw (rad); every value finite."""

    x: float
    y: float
    z: float
    yaw: float = 0.0

    def __post_init__(self) -> None:
        for name in ("x", "y", "z", "yaw"):
            v = getattr(self, name)
            if not (isinstance(v, numbers.Real) and math.isfinite(v)):
                raise ValueError(f"Pose.{name} must be a finite number, got {v!r}")

    @property
    def position(self) -> tuple[float, float, float]:
        return (float(self.x), float(self.y), float(self.z))

    def with_yaw(self, yaw: float) -> "Pose":
        return Pose(self.x, self.y, self.z, yaw)
