"""What a mission records as it flies: one row per image, one per descent, and the whole result."""
from __future__ import annotations

import time
from collections import Counter
from contextlib import contextmanager
from dataclasses import dataclass
from dataclasses import field as dataclass_field
from typing import Iterator

from perception.field_map import FieldMap
from sim.core.field import Field
from sim.core.pose import Pose
from sim.core.summary import RegionSummary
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
    sigma: float  # vegetation ratio predicted over the stop's footprint (crop + weed)
    crop: float  # predicted crop share there
    weed: float  # predicted weed share there
    uncertainty: float  # mean 1 - softmax margin there
    miou: float
    segment_s: float  # wall time of the network call
    compute_s: float  # what the mission charged for it (see Compute), or the fixed --compute-time
    leg_flown_s: float
    leg_ruckig_s: float
    capture_speed_mps: float

    @property
    def summary(self) -> RegionSummary:
        return RegionSummary(self.crop, self.weed, self.uncertainty)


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
    stage_wall_s: dict = dataclass_field(default_factory=dict)
    first_waypoint_s: float | None = None  # wall seconds from process start to the first waypoint
    decisions: dict = dataclass_field(default_factory=dict)  # image index -> what the strategy decided there and why
    precision: str = ""  # the network's precision (perception.inference)
    precision_reason: str = ""  # why that precision (perception.precision: measured, cached or forced)
    device: str = ""  # where the network ran: cpu or cuda
    context_pass: str = "off"  # the network's context pass (perception.context_pass), described


class StageClock:
    """Wall seconds spent in each stage of the mission loop (a speed report, not mission time)."""

    def __init__(self) -> None:
        self._s: dict[str, float] = {}

    @contextmanager
    def __call__(self, stage: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self._s[stage] = self._s.get(stage, 0.0) + time.perf_counter() - t0

    def totals(self) -> dict[str, float]:
        return dict(self._s)


class Compute:
    """Times one compute step (the network, a decision) two ways.

    wall_s is the wall time; network_s, which `--compute-time measured` charges to the mission, is
    the process CPU time over the step divided by the threads it may use on a quiet machine
    (`threads`): the time that work takes on this machine's cores when it has them to itself.
    The CPU time of a step hardly depends on how many threads run it, so a network that falls
    back to one thread because another process is busy (sim.core.threads) is charged the same.
    """

    def __init__(self, threads: int) -> None:
        self.threads = max(1, int(threads))
        self.wall_s = self.network_s = 0.0

    def __enter__(self) -> "Compute":
        self._wall0, self._cpu0 = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc) -> None:
        self.wall_s = time.perf_counter() - self._wall0
        self.network_s = min(self.wall_s, (time.process_time() - self._cpu0) / self.threads)


def images_per_gsd(images: list[ImageRecord]) -> dict[str, int]:
    counts = Counter(f"{r.gsd_cm:.2f}" for r in images)
    return dict(sorted(counts.items(), key=lambda kv: float(kv[0])))
