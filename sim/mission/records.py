"""What a mission records as it flies: one row per image, one per descent, and the whole result."""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from dataclasses import field as dataclass_field

from perception.field_map import FieldMap
from sim.core.field import Field
from sim.core.pose import Pose
from sim.flight.simulator import FlightSim, LegResult
from sim.mission.config import MissionConfig


@dataclass(frozen=True)
class ImageRecord:
    """One capture of the mission and what was made of it."""

    index: int
    kind: str  # "coverage" or "descent"
    time_s: float
    pose: Pose
    gsd_cm: float
    sigma: float
    miou: float
    segment_s: float
    leg_flown_s: float
    leg_ruckig_s: float
    capture_speed_mps: float


@dataclass(frozen=True)
class DescentRecord:
    parent_image: int
    altitude_m: float
    gsd_cm: float
    images: int
    sigma_hmax: float
    sigma_hprime: float
    learned: bool


@dataclass
class MissionResult:
    """What a mission produced; sim.mission.results scores it and turns it into files."""

    config: MissionConfig
    field: Field
    status: str
    images: list[ImageRecord]
    descents: list[DescentRecord]
    legs: list[LegResult]
    field_map: FieldMap
    flight: FlightSim
    renderer: str
    init: dict
    wall_s: float
    scores: dict = dataclass_field(default_factory=dict)


def images_per_gsd(images: list[ImageRecord]) -> dict[str, int]:
    counts = Counter(f"{r.gsd_cm:.2f}" for r in images)
    return dict(sorted(counts.items(), key=lambda kv: float(kv[0])))
