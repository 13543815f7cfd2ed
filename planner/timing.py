"""What a plan costs in mission time, priced before it is flown.

The planner does not fly; the conductor injects `leg_s(a, b)`, the duration of one rest-to-rest
leg between two points (the flight's own Ruckig trajectory with the flight's limits), so the
prices here use the same kinematics as the flight. Each extra image also costs the compute
hover (segmentation and decision) at that stop.

Sequential descents (Route's default mode) are priced by descent_time_s. Chained descents
(Route(chain=True): a row's chosen regions flown in one low pass after the row) by
opening_descent_time_s for a row's first chosen region and chained_descent_time_s for each
further region adjacent to a chosen one at the same altitude; transit_time_s prices what a low
pass flies past unchosen stops; chain_price_s adds them up for one row, and low_pass_time_s
prices a row's low pass as the route plans it. The chain prices
are differences of path times of low passes that planner.route itself plans, on a canonical
interior row, so they price what is flown (the settling at each stop is not priced: measured at
under 0.01 s a leg).
"""
from __future__ import annotations

from typing import Callable, Iterable, Mapping, Sequence

from planner.coverage import descent_plan
from planner.route import COVERAGE, Route
from sim.core.camera import CameraModel
from sim.core.pose import Pose

Point = tuple[float, float, float]
LegDuration = Callable[[Point, Point], float]
"""Seconds of a rest-to-rest leg from one point to another (world metres)."""


def path_time_s(poses: Sequence[Pose], leg_s: LegDuration) -> float:
    """Sum of the leg durations along consecutive poses."""
    points = [p.position for p in poses]
    return sum(leg_s(a, b) for a, b in zip(points, points[1:]))


def descent_time_s(camera: CameraModel, leg_s: LegDuration, h_max: float, h_prime: float,
                   per_image_compute_s: float) -> float:
    """Extra mission time of one descent at h_prime over an interior h_max region.

    Legs of w_i -> sub-plan -> w_{i+1} minus the direct leg w_i -> w_{i+1}, plus the compute
    hover at each extra image.
    """
    fw, _ = camera.footprint(h_max)
    parent, nxt = Pose(0.0, 0.0, h_max), Pose(fw, 0.0, h_max)
    sub = descent_plan(camera, parent, h_prime, nxt)
    via = path_time_s([parent, *sub, nxt], leg_s)
    return via - path_time_s([parent, nxt], leg_s) + len(sub) * per_image_compute_s


def plan_time_s(plan: Sequence[Pose], leg_s: LegDuration, per_image_compute_s: float) -> float:
    """Mission time of a plan from its first waypoint: its legs plus the compute hover at every stop."""
    return path_time_s(plan, leg_s) + len(plan) * per_image_compute_s


# ---------------------------------------------------------------------- chained descents
def low_pass_time_s(camera: CameraModel, leg_s: LegDuration, h_max: float, row_length: int,
                    chosen: Mapping[int, float], per_image_compute_s: float) -> float:
    """Extra mission time of one row's low pass, as the route (chain mode) plans it, on a
    canonical interior row: `row_length` coverage stops one footprint apart flown west to east,
    the next row one footprint south, the regions at positions `chosen` (0 .. row_length - 1 in
    the order flown; position -> altitude) descended to.

    The legs from the row's last stop through the low pass to the next row's first stop (from
    whichever end the route starts it: the rest of a rectangular field takes as long from
    either end), minus the plain leg from the row's last stop to the next row's start, plus the
    compute hover at each extra image. Not for the field's last row, whose low pass does not
    climb back (the mission ends on its last stop)."""
    if not (isinstance(row_length, int) and row_length >= 1):
        raise ValueError(f"row_length must be an int >= 1, got {row_length!r}")
    if any(not (0 <= i < row_length) for i in chosen):
        raise ValueError(f"chosen positions {sorted(chosen)} outside a row of {row_length} stops")
    fw, fh = camera.footprint(h_max)
    row = [Pose(i * fw, 0.0, h_max) for i in range(row_length)]
    coverage = row + [Pose(p.x, -fh, h_max) for p in reversed(row)]
    route = Route(coverage, camera, chain=True)
    path: list[Pose] = []
    for stop in route:
        if stop.kind == COVERAGE and stop.index < row_length:
            if stop.index in chosen:
                route.descend(stop, chosen[stop.index], stop.index, 0.0)
            if stop.index == row_length - 1:
                path.append(stop.pose)
            continue
        path.append(stop.pose)
        if stop.kind == COVERAGE:
            break
        route.observe(stop, None)
    extra_images = len(path) - 2
    return (path_time_s(path, leg_s) - path_time_s([row[-1], coverage[row_length]], leg_s)
            + extra_images * per_image_compute_s)


def _at(positions: Iterable[int], h_prime: float) -> dict[int, float]:
    return {i: h_prime for i in positions}


_CHAIN_SPAN = 5  # regions of the canonical row over which the chained price is averaged


def opening_descent_time_s(camera: CameraModel, leg_s: LegDuration, h_max: float, h_prime: float,
                           per_image_compute_s: float) -> float:
    """Extra mission time of a row's first chosen region in chain mode (Route(chain=True)).

    The high pass over the row is flown anyway. Priced on an interior region that is the last
    of its row, with the next row starting right below it (low_pass_time_s of a row of one): the
    descent from the row's last stop (the region's own h_max stop) to the sub-plan, the
    sub-plan, and the climb to the next row's first stop, minus the plain leg between those two
    stops, plus the compute hover at each extra image. A low pass over k adjacent regions at one
    altitude that ends the row costs opening + (k - 1) x chained (chained_descent_time_s).
    Elsewhere in a row it flies past unchosen stops: transit_time_s.
    """
    return low_pass_time_s(camera, leg_s, h_max, 1, {0: h_prime}, per_image_compute_s)


def chained_descent_time_s(camera: CameraModel, leg_s: LegDuration, h_max: float, h_prime: float,
                           per_image_compute_s: float) -> float:
    """Extra mission time of one more region, adjacent to a chosen one at the same altitude, in a
    row's low pass: its sub-plan plus the direct leg from the neighbour's sub-plan at h_prime (no
    vertical legs), plus the compute hover at its images.

    Priced as the difference of path times of two canonical low passes (low_pass_time_s): a
    whole row of _CHAIN_SPAN chosen regions minus a row of one, over the _CHAIN_SPAN - 1 regions
    added. Averaged over an even number of them because sub-plans whose grid overhangs the
    footprint (2.0 cm/px: 2 x 2 images of 9.6 m x 7.2 m over 14.4 m x 10.8 m) alternate between
    two start corners along a chain.
    """
    whole = low_pass_time_s(camera, leg_s, h_max, _CHAIN_SPAN, _at(range(_CHAIN_SPAN), h_prime), per_image_compute_s)
    one = opening_descent_time_s(camera, leg_s, h_max, h_prime, per_image_compute_s)
    return (whole - one) / (_CHAIN_SPAN - 1)


TRANSITS = ("approach", "gap", "return")


def transit_time_s(camera: CameraModel, leg_s: LegDuration, h_max: float, h_prime: float, stops: int,
                   kind: str) -> float:
    """Extra time of a low pass at h_prime for flying past `stops` unchosen coverage stops of its
    row, beyond opening + (k - 1) x chained, on the canonical row of low_pass_time_s:

    - "approach": the low pass starts at the row's last stop, `stops` stops after the last chosen
      region (a longer descent leg to its sub-plan);
    - "gap": `stops` unchosen regions between two chosen ones (a longer leg at h_prime);
    - "return": the low pass ends over a region `stops` stops from the nearer end of the row (the
      next row starts at one of its ends): the climb leg from the opening's sub-plan to the next
      row's start `stops` stops along the row, minus the climb to the start right below it.

    No compute: these add legs, not images. 0 for stops == 0.
    """
    if kind not in TRANSITS:
        raise ValueError(f"transit kind must be one of {TRANSITS}, got {kind!r}")
    if not (isinstance(stops, int) and stops >= 0):
        raise ValueError(f"transit stops must be an int >= 0, got {stops!r}")
    if stops == 0:
        return 0.0
    opening = opening_descent_time_s(camera, leg_s, h_max, h_prime, 0.0)
    chained = chained_descent_time_s(camera, leg_s, h_max, h_prime, 0.0)
    if kind == "approach":  # one region, the row's first, and `stops` stops after it
        return low_pass_time_s(camera, leg_s, h_max, stops + 1, {0: h_prime}, 0.0) - opening
    if kind == "gap":  # the row's two ends chosen, `stops` stops between them
        return low_pass_time_s(camera, leg_s, h_max, stops + 2, {0: h_prime, stops + 1: h_prime}, 0.0) - opening - chained
    # the climb from the opening's sub-plan to a next-row start `stops` stops further along
    fw, fh = camera.footprint(h_max)
    parent, below = Pose(0.0, 0.0, h_max), Pose(0.0, -fh, h_max)
    last = descent_plan(camera, parent, h_prime, below)[-1].position
    return leg_s(last, (-stops * fw, -fh, h_max)) - leg_s(last, below.position)


def chain_price_s(camera: CameraModel, leg_s: LegDuration, h_max: float, h_prime: float, row_length: int,
                  chosen: Iterable[int], per_image_compute_s: float) -> float:
    """The time model's price of a row's low pass over the regions at positions `chosen` (in the
    order flown), all at h_prime, assembled from the per-region prices:

        opening + (k - 1) x chained + approach(stops after the last chosen one)
        + sum of gap(unchosen stops between two chosen ones)
        + return(stops from the first chosen one to the nearer end of the row)

    (opening_descent_time_s, chained_descent_time_s, transit_time_s). Against low_pass_time_s
    (what the route flies), measured over every pattern of rows of 1 - 6 stops at 16.5 m: within
    3.6 % where the chosen regions reach the row's end and its low pass ends at an end of the row
    (no approach, no return); over all patterns within 5.1 / 6.4 / 4.7 / 2.3 % at 1.0 / 1.5 /
    2.0 / 2.5 cm/px, worst for a few chosen regions in mid-row, where the approach and the return
    interact (a sub-plan of an even number of rows ends on the side it started from).
    The decision rule prices a region with a chosen neighbour at the same altitude as chained,
    else as an opening: across a gap that is a second opening where chained + gap is flown.
    """
    cols = sorted(set(chosen))
    if not cols:
        return 0.0
    if cols[0] < 0 or cols[-1] >= row_length:
        raise ValueError(f"chosen positions {cols} outside a row of {row_length} stops")
    total = (opening_descent_time_s(camera, leg_s, h_max, h_prime, per_image_compute_s)
             + (len(cols) - 1) * chained_descent_time_s(camera, leg_s, h_max, h_prime, per_image_compute_s))
    total += transit_time_s(camera, leg_s, h_max, h_prime, row_length - 1 - cols[-1], "approach")
    for a, b in zip(cols, cols[1:]):
        total += transit_time_s(camera, leg_s, h_max, h_prime, b - a - 1, "gap")
    total += transit_time_s(camera, leg_s, h_max, h_prime, min(cols[0], row_length - 1 - cols[0]), "return")
    return total
