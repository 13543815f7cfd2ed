"""The mission's route: the coverage plan, with descents inserted as decisions are made.

The route is walked stop by stop. Observations are opaque to the route (the conductor's captures
and predictions). Two modes:

Sequential (the default). When the decision at a coverage stop is to descend, the
sub-lawnmower over that stop's footprint (clipped to the field, without stops over no-data) is
inserted right after it, its start corner towards the next coverage stop, and a `Descent` keeps
what its stops observe until the last one is in; the conductor then learns from it. One descent
is under way at a time; every descent climbs back to h_max.

Chained (`Route(..., chain=True)`). The coverage plan is a boustrophedon of rows (consecutive
stops at the same place across the lanes: equal y north-up, coverage_rows). `descend` at a coverage stop only records the region as chosen. Once the last
coverage stop of a row has been reached and decided (when the iteration asks for the next
stop), the route inserts the row's *low pass*: the chosen regions' sub-plans in reverse row
order (from the last chosen region back towards the first), joined by direct legs at low
altitude: no climb to h_max in between, one direct leg between sub-plans at different altitudes.
The start corners of all its sub-plans are chosen together (`low_pass_plan`): the shortest
straight-line path from the row's last stop through the sub-plans to the next coverage stop,
the criterion descent_plan uses for one sub-plan. After a low pass the next row is flown in
reverse if that makes this path shorter (it starts from the end nearest to where the low pass
ends); the rows after it are reversed with it, so the remaining stops stay a boustrophedon and
every coverage stop is visited exactly once. Without descents the route is the coverage plan.
Several descents can be pending at once: every stop of a low pass carries its `Descent`
(`Stop.descent`), and `observe` returns a descent when its last stop is in. A chosen descent's
`stops` is 0 until its row's low pass is planned.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterator, Sequence

from planner.coverage import descent_candidates, descent_plan, footprint
from sim.core.camera import CameraModel
from sim.core.datamask import DataMask
from sim.core.geometry import OrientedRect, Rect
from sim.core.pose import Pose

COVERAGE, DESCENT = "coverage", "descent"
_ROW_TOL_M = 1e-6
_LENGTH_TOL_M = 1e-9


@dataclass
class Descent:
    """A descent under way: over which region, to which altitude, and what its stops saw so far."""

    parent_image: int
    region: Rect | OrientedRect
    sigma_hmax: float
    altitude_m: float
    stops: int
    observations: list[Any] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        return self.stops > 0 and len(self.observations) == self.stops


@dataclass(frozen=True)
class Stop:
    """One full stop of the route: where, whether it belongs to the coverage plan or a descent,
    and (for a descent stop) the descent it belongs to."""

    pose: Pose
    kind: str  # COVERAGE | DESCENT
    index: int  # position in the route when it was reached
    descent: Descent | None = field(default=None, compare=False)


def _dist(a: Pose, b: Pose) -> float:
    return math.dist(a.position, b.position)


def _length(poses: Sequence[Pose]) -> float:
    return sum(_dist(a, b) for a, b in zip(poses, poses[1:]))


def low_pass_plan(
    camera: CameraModel,
    start: Pose,
    regions: Sequence[tuple[Pose, float]],
    next_waypoint: Pose | None = None,
    within: Rect | None = None,
    data: DataMask | None = None,
) -> tuple[list[list[Pose]], float]:
    """(sub-plans, path length) of a low pass: from `start` through the sub-plans of `regions`
    ((parent waypoint, altitude) in the order flown) to `next_waypoint`, one direct leg between
    consecutive sub-plans.

    Each sub-plan is one of descent_candidates' (clipped to `within`, no-data stops left out);
    the start corners are those of the shortest straight-line path start -> sub-plans ->
    next_waypoint (dynamic programming over the corners; ties keep the order nw, ne, sw, se).
    With one region and `start` its parent this is descent_plan(..., next_waypoint). Without
    `next_waypoint` the path ends at the last sub-plan's last stop.
    """
    if not regions:
        return [], (0.0 if next_waypoint is None else _dist(start, next_waypoint))
    options: list[list[list[Pose]]] = []
    for parent, altitude in regions:
        subs = [sub for _, sub in descent_candidates(camera, parent, altitude, within, data) if sub]
        if not subs:
            raise ValueError(f"low_pass_plan: the descent over {footprint(camera, parent)} has no stop with data")
        options.append(subs)
    # cost[c]: shortest path from start to the end of region j's sub-plan c; back[j][c]: previous corner
    cost = [_dist(start, sub[0]) + _length(sub) for sub in options[0]]
    back: list[list[int]] = [[-1] * len(options[0])]
    for j in range(1, len(options)):
        prev = options[j - 1]
        new_cost, new_back = [], []
        for sub in options[j]:
            best, arg = math.inf, -1
            for c, p in enumerate(prev):
                v = cost[c] + _dist(p[-1], sub[0])
                if v < best - _LENGTH_TOL_M:
                    best, arg = v, c
            new_cost.append(best + _length(sub))
            new_back.append(arg)
        cost, back = new_cost, back + [new_back]
    total = [v + (0.0 if next_waypoint is None else _dist(sub[-1], next_waypoint))
             for v, sub in zip(cost, options[-1])]
    best, arg = math.inf, -1
    for c, v in enumerate(total):
        if v < best - _LENGTH_TOL_M:
            best, arg = v, c
    chosen = [arg]
    for j in range(len(options) - 1, 0, -1):
        chosen.append(back[j][chosen[-1]])
    chosen.reverse()
    return [options[j][c] for j, c in enumerate(chosen)], best


def across(p: Pose) -> float:
    """A waypoint's position across its sweep's lanes (y for a north-up plan, yaw 0)."""
    return -p.x * math.sin(p.yaw) + p.y * math.cos(p.yaw)


def coverage_rows(coverage: Sequence[Pose]) -> list[int]:
    """Row number of each coverage waypoint: consecutive waypoints at the same place across the
    lanes (equal y, north-up) share a row."""
    rows: list[int] = []
    for i, p in enumerate(coverage):
        if i == 0:
            rows.append(0)
        else:
            rows.append(rows[-1] + (abs(across(p) - across(coverage[i - 1])) > _ROW_TOL_M))
    return rows


class Route:
    """Iterate over the stops; `descend` inserts a descent after the current coverage stop
    (sequential) or records it for its row's low pass (chain=True)."""

    def __init__(self, coverage: list[Pose], camera: CameraModel, within: Rect | None = None,
                 data: DataMask | None = None, chain: bool = False) -> None:
        if not coverage:
            raise ValueError("Route needs at least one coverage waypoint")
        self.camera = camera
        self.within = within
        self.data = data
        self.chain = bool(chain)
        self._poses: list[Pose] = list(coverage)
        self._kinds: list[str] = [COVERAGE] * len(coverage)
        self._descents: list[Descent | None] = [None] * len(coverage)
        self._rows: list[int | None] = list(coverage_rows(coverage))
        self._next = 0
        self.pending: Descent | None = None  # sequential mode: the descent under way
        # chain mode
        self._chosen: dict[int, Descent] = {}  # route index of a coverage stop -> its descent
        self._row_chosen: dict[int, list[tuple[Pose, Descent]]] = {}  # row -> chosen, in flight order
        self._planned_rows: set[int] = set()
        self._pending: list[Descent] = []
        self.reversed_rows = False  # chain mode: the remaining rows fly opposite to the coverage plan

    def __len__(self) -> int:
        return len(self._poses)

    @property
    def poses(self) -> list[Pose]:
        return list(self._poses)

    @property
    def kinds(self) -> list[str]:
        return list(self._kinds)

    @property
    def pending_descents(self) -> list[Descent]:
        """Descents chosen (chain mode) or inserted whose last observation is not in yet."""
        if self.chain:
            return list(self._pending)
        return [] if self.pending is None else [self.pending]

    def __iter__(self) -> Iterator[Stop]:
        while True:
            if self.chain:
                self._insert_low_pass_if_due()
            if self._next >= len(self._poses):
                return
            i = self._next
            self._next += 1
            yield Stop(self._poses[i], self._kinds[i], i, self._descents[i])

    @property
    def done(self) -> int:
        """Stops reached so far."""
        return self._next

    def region(self, stop: Stop) -> Rect | OrientedRect:
        """The ground a stop's image covers (its footprint, turned by the stop's yaw)."""
        return footprint(self.camera, stop.pose)

    def descend(self, stop: Stop, altitude_m: float, parent_image: int, sigma_hmax: float) -> Descent:
        """Sequential: insert the descent over `stop`'s footprint right after it (start corner
        towards the next coverage stop). Chain mode: record it for the row's low pass. Returns
        its bookkeeping."""
        if stop.kind != COVERAGE or stop.index != self._next - 1:
            raise ValueError("Route.descend: only the coverage stop just reached can be descended from")
        if self.chain:
            return self._choose(stop, altitude_m, parent_image, sigma_hmax)
        if self.pending is not None:
            raise ValueError("Route.descend: the previous descent is not complete")
        nxt = self._poses[self._next] if self._next < len(self._poses) else None
        sub = descent_plan(self.camera, stop.pose, altitude_m, nxt, within=self.within, data=self.data)
        self.pending = Descent(parent_image, self.region(stop), sigma_hmax, altitude_m, len(sub))
        self._insert(self._next, sub, self.pending)
        return self.pending

    def observe(self, stop: Stop, observation: Any) -> Descent | None:
        """Record a descent stop's observation; returns the descent once its last stop is in."""
        if self.chain:
            descent = stop.descent
            if stop.kind != DESCENT or descent is None or not any(d is descent for d in self._pending):
                raise ValueError("Route.observe: not a stop of a descent under way")
            descent.observations.append(observation)
            if not descent.complete:
                return None
            self._pending = [d for d in self._pending if d is not descent]
            return descent
        if stop.kind != DESCENT or self.pending is None:
            raise ValueError("Route.observe: not a stop of a descent under way")
        self.pending.observations.append(observation)
        if not self.pending.complete:
            return None
        finished, self.pending = self.pending, None
        return finished

    def chain_context(self, stop: Stop) -> float | None:
        """Chain mode: the altitude chosen for the previous coverage stop of `stop`'s row (in the
        order flown); None when it was not chosen, `stop` is the first of its row, or not chain mode."""
        if not self.chain or stop.kind != COVERAGE:
            return None
        prev = stop.index - 1
        if prev < 0 or self._kinds[prev] != COVERAGE or self._rows[prev] != self._rows[stop.index]:
            return None
        chosen = self._chosen.get(prev)
        return None if chosen is None else chosen.altitude_m

    # ------------------------------------------------------------------ internals
    def _insert(self, at: int, poses: list[Pose], descent: Descent) -> None:
        n = len(poses)
        self._poses[at:at] = poses
        self._kinds[at:at] = [DESCENT] * n
        self._descents[at:at] = [descent] * n
        self._rows[at:at] = [None] * n

    def _choose(self, stop: Stop, altitude_m: float, parent_image: int, sigma_hmax: float) -> Descent:
        if stop.index in self._chosen:
            raise ValueError("Route.descend: this stop's region is already chosen")
        # checked now, not when the row ends: an altitude above the stop, a region outside the field
        if not any(sub for _, sub in descent_candidates(self.camera, stop.pose, altitude_m, self.within, self.data)):
            raise ValueError(f"Route.descend: the descent over {self.region(stop)} has no stop with data")
        descent = Descent(parent_image, self.region(stop), sigma_hmax, altitude_m, 0)
        self._chosen[stop.index] = descent
        self._row_chosen.setdefault(self._rows[stop.index], []).append((stop.pose, descent))
        self._pending.append(descent)
        return descent

    def _insert_low_pass_if_due(self) -> None:
        """After the last coverage stop of a row (decided): insert its low pass, and reverse the
        remaining rows if the next one then starts nearer."""
        last = self._next - 1
        if last < 0 or self._kinds[last] != COVERAGE:
            return
        row = self._rows[last]
        if self._next < len(self._poses) and self._rows[self._next] == row:
            return  # not the row's last stop
        if row in self._planned_rows:
            return
        self._planned_rows.add(row)
        chosen = self._row_chosen.pop(row, [])
        if not chosen:
            return
        regions = [(pose, d.altitude_m) for pose, d in reversed(chosen)]
        start = self._poses[last]
        # the remaining stops are all coverage stops (low passes go in only here, at _next)
        tail = self._next
        options: list[tuple[bool, Pose | None]] = [(False, self._poses[tail] if tail < len(self._poses) else None)]
        if tail < len(self._poses):
            end = tail
            while end + 1 < len(self._poses) and self._rows[end + 1] == self._rows[tail]:
                end += 1
            if end > tail:
                options.append((True, self._poses[end]))
        best = None
        for flip, nxt in options:
            subs, length = low_pass_plan(self.camera, start, regions, nxt, self.within, self.data)
            if best is None or length < best[2] - _LENGTH_TOL_M:
                best = (flip, subs, length)
        flip, subs, _ = best
        if flip:
            self._reverse_remaining_rows(tail)
        at = self._next
        for (_, descent), sub in zip(reversed(chosen), subs):
            descent.stops = len(sub)
            self._insert(at, sub, descent)
            at += len(sub)

    def _reverse_remaining_rows(self, start: int) -> None:
        """Reverse every remaining row in place (rows stay in order): still a boustrophedon."""
        i = start
        while i < len(self._poses):
            j = i
            while j + 1 < len(self._poses) and self._rows[j + 1] == self._rows[i]:
                j += 1
            self._poses[i:j + 1] = self._poses[i:j + 1][::-1]
            i = j + 1
        self.reversed_rows = not self.reversed_rows
