"""The mission's route: the coverage plan, with descents inserted as decisions are made.

The route is walked stop by stop. When the decision at a coverage stop is to descend, the
sub-lawnmower over that stop's footprint (clipped to the field, without stops over no-data) is
inserted right after it, and
a `Descent` keeps what its stops observe until the last one is in; the conductor then learns from
it. Observations are opaque to the route (the conductor's captures and predictions).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterator

from planner.coverage import descent_plan, footprint_rect
from sim.core.camera import CameraModel
from sim.core.datamask import DataMask
from sim.core.geometry import Rect
from sim.core.pose import Pose

COVERAGE, DESCENT = "coverage", "descent"


@dataclass(frozen=True)
class Stop:
    """One full stop of the route: where, and whether it belongs to the coverage plan or a descent."""

    pose: Pose
    kind: str  # COVERAGE | DESCENT
    index: int  # position in the route when it was reached


@dataclass
class Descent:
    """A descent under way: over which region, to which altitude, and what its stops saw so far."""

    parent_image: int
    region: Rect
    sigma_hmax: float
    altitude_m: float
    stops: int
    observations: list[Any] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        return len(self.observations) == self.stops


class Route:
    """Iterate over the stops; `descend` inserts a descent after the current coverage stop."""

    def __init__(self, coverage: list[Pose], camera: CameraModel, within: Rect | None = None,
                 data: DataMask | None = None) -> None:
        if not coverage:
            raise ValueError("Route needs at least one coverage waypoint")
        self.camera = camera
        self.within = within
        self.data = data
        self._poses: list[Pose] = list(coverage)
        self._kinds: list[str] = [COVERAGE] * len(coverage)
        self._next = 0
        self.pending: Descent | None = None

    def __len__(self) -> int:
        return len(self._poses)

    @property
    def poses(self) -> list[Pose]:
        return list(self._poses)

    def __iter__(self) -> Iterator[Stop]:
        while self._next < len(self._poses):
            i = self._next
            self._next += 1
            yield Stop(self._poses[i], self._kinds[i], i)

    @property
    def done(self) -> int:
        """Stops reached so far."""
        return self._next

    def region(self, stop: Stop) -> Rect:
        """The ground a stop's image covers (axis-aligned footprint)."""
        return footprint_rect(self.camera, stop.pose)

    def descend(self, stop: Stop, altitude_m: float, parent_image: int, sigma_hmax: float) -> Descent:
        """Insert the descent over `stop`'s footprint right after it (start corner towards the next
        coverage stop) and return its bookkeeping."""
        if stop.kind != COVERAGE or stop.index != self._next - 1:
            raise ValueError("Route.descend: only the coverage stop just reached can be descended from")
        if self.pending is not None:
            raise ValueError("Route.descend: the previous descent is not complete")
        nxt = self._poses[self._next] if self._next < len(self._poses) else None
        sub = descent_plan(self.camera, stop.pose, altitude_m, nxt, within=self.within, data=self.data)
        self._poses[self._next:self._next] = sub
        self._kinds[self._next:self._next] = [DESCENT] * len(sub)
        self.pending = Descent(parent_image, self.region(stop), sigma_hmax, altitude_m, len(sub))
        return self.pending

    def observe(self, stop: Stop, observation: Any) -> Descent | None:
        """Record a descent stop's observation; returns the descent once its last stop is in."""
        if stop.kind != DESCENT or self.pending is None:
            raise ValueError("Route.observe: not a stop of a descent under way")
        self.pending.observations.append(observation)
        if not self.pending.complete:
            return None
        finished, self.pending = self.pending, None
        return finished
