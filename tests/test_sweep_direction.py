"""Coverage along a sweep direction: lanes along it, images at its yaw, footprints tiling the
field's extent in the sweep frame; descents at the parent's yaw. No PyBullet."""
import math

import numpy as np
import pytest

from planner.coverage import (
    coverage_plan,
    descent_plan,
    field_lawnmower,
    footprint,
    sweep_direction_deg,
)
from planner.route import Route, coverage_rows
from sim.core.camera import CameraModel, ground_footprint_polygon
from sim.core.datamask import DataMask
from sim.core.geometry import OrientedRect, Rect
from sim.core.pose import Pose

CAM = CameraModel()
H_MAX = CAM.altitude_for_gsd(0.03)  # footprint 14.4 m x 10.8 m
FW, FH = CAM.footprint(H_MAX)


def _strip(angle_deg: float, length=90.0, width=14.0, size=(100.0, 80.0)) -> DataMask:
    """A field whose data is a length x width strip turned by angle_deg about the field's centre."""
    a = math.radians(angle_deg)
    cx, cy = size[0] / 2, size[1] / 2
    corners = [(cx + u * math.cos(a) - v * math.sin(a), cy + u * math.sin(a) + v * math.cos(a))
               for u, v in ((-length / 2, -width / 2), (length / 2, -width / 2), (length / 2, width / 2), (-length / 2, width / 2))]
    return DataMask.from_polygon(np.array(corners), *size, cell_m=0.25)


def _data_points(data: DataMask) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = np.nonzero(data.cells)
    return (cols + 0.5) * data.cell_m, data.height_m - (rows + 0.5) * data.cell_m


def _uncovered(plan, data) -> int:
    x, y = _data_points(data)
    seen = np.zeros(x.shape, bool)
    for w in plan:
        f = footprint(CAM, w)
        seen |= f.inside(x, y)
    return int((~seen).sum())


def test_direction_zero_is_the_north_up_plan():
    data = _strip(0.0)
    assert coverage_plan(CAM, data, H_MAX, 0.1, direction_deg=0.0) == coverage_plan(CAM, data, H_MAX, 0.1)


@pytest.mark.parametrize("direction", [0.0, 30.0, 45.0, -60.0, 90.0])
def test_footprints_cover_every_data_cell(direction):
    data = _strip(30.0)
    plan = coverage_plan(CAM, data, H_MAX, margin_m=0.1, direction_deg=direction)
    assert plan and all(w.yaw == pytest.approx(math.radians(direction)) for w in plan)
    assert _uncovered(plan, data) == 0


def test_the_fields_own_direction_flies_fewer_waypoints():
    data = _strip(30.0)
    assert sweep_direction_deg(data) == pytest.approx(30.0, abs=0.5)
    north_up = coverage_plan(CAM, data, H_MAX, margin_m=0.1)
    along = coverage_plan(CAM, data, H_MAX, margin_m=0.1, direction_deg=sweep_direction_deg(data))
    # 90 m x 14 m along 30 degrees: 7 x 2 footprints; north-up crosses it diagonally
    assert len(along) == 14
    assert len(north_up) > len(along)
    assert _uncovered(along, data) == 0


def test_rows_follow_the_lanes():
    plan = field_lawnmower(CAM, 40.0, 30.0, H_MAX, direction_deg=30.0)
    rows = coverage_rows(plan)
    assert rows == sorted(rows) and rows[-1] >= 2
    a = math.radians(30.0)
    for p, q, rp, rq in zip(plan, plan[1:], rows, rows[1:]):
        dx, dy = q.x - p.x, q.y - p.y
        along, across = dx * math.cos(a) + dy * math.sin(a), -dx * math.sin(a) + dy * math.cos(a)
        if rp == rq:  # along a lane: whole footprint widths (stops over no data left out), none across
            assert abs(across) < 1e-9 and round(abs(along) / FW) >= 1
            assert abs(along) / FW == pytest.approx(round(abs(along) / FW))
        else:  # the next lane: one footprint height towards -v
            assert across == pytest.approx(-FH)


def test_footprint_matches_the_camera_projection_at_any_yaw():
    pose = Pose(12.0, 7.0, H_MAX, math.radians(37.0))
    f = footprint(CAM, pose)
    corners = ground_footprint_polygon(CAM, pose)
    u, v = f.to_local(corners[:, 0], corners[:, 1])
    assert sorted(np.round(np.abs(u), 6)) == [round(FW / 2, 6)] * 4
    assert sorted(np.round(np.abs(v), 6)) == [round(FH / 2, 6)] * 4
    assert isinstance(footprint(CAM, Pose(0, 0, H_MAX, math.pi / 2)), Rect)


def test_descent_at_a_yaw_tiles_the_parent_inside_the_field():
    field = Rect(0.0, 0.0, 60.0, 40.0)
    data = DataMask.everywhere(60.0, 40.0)
    parent = Pose(0.5, 20.0, H_MAX, math.radians(40.0))  # half of it lies past the west edge
    low = CAM.altitude_for_gsd(0.01)
    sub = descent_plan(CAM, parent, low, within=field, data=data)
    assert sub and all(w.yaw == parent.yaw and w.z == low for w in sub)
    region = footprint(CAM, parent).intersection(field)
    xs, ys = np.meshgrid(np.linspace(0, 60, 241), np.linspace(0, 40, 161))
    xs, ys = xs.ravel(), ys.ravel()
    want = region.inside(xs, ys)
    seen = np.zeros(xs.shape, bool)
    for w in sub:
        seen |= footprint(CAM, w).inside(xs, ys)
    assert want.any() and not (want & ~seen).any()
    # no stop wholly outside the field: each sees some ground inside it
    assert all(footprint(CAM, w).overlaps(field) for w in sub)
    # fewer stops than the unclipped parent needs
    assert len(sub) < len(descent_plan(CAM, parent, low))


def test_route_regions_and_descents_keep_the_yaw():
    data = _strip(30.0)
    plan = coverage_plan(CAM, data, H_MAX, margin_m=0.1, direction_deg=30.0)
    route = Route(plan, CAM, within=Rect(0, 0, 100, 80), data=data)
    stops = iter(route)
    stop = next(stops)
    region = route.region(stop)
    assert isinstance(region, OrientedRect) and region.angle == pytest.approx(math.radians(30.0))
    descent = route.descend(stop, CAM.altitude_for_gsd(0.015), 0, 0.0)
    inserted = [next(stops) for _ in range(descent.stops)]
    assert all(s.pose.yaw == stop.pose.yaw for s in inserted)


def test_no_data_gives_an_empty_plan_and_a_north_up_direction():
    empty = DataMask(np.zeros((4, 4), bool), 1.0, 4.0, 4.0)
    assert coverage_plan(CAM, empty, H_MAX, direction_deg=30.0) == []
    assert sweep_direction_deg(empty) == 0.0
    with pytest.raises(ValueError, match="direction_deg"):
        coverage_plan(CAM, DataMask.everywhere(10, 10), H_MAX, direction_deg=math.nan)


def test_oriented_count_is_exact_on_cells():
    data = DataMask(np.eye(8, dtype=bool), 1.0, 8.0, 8.0)  # the diagonal from the north-west corner
    along = OrientedRect(4.0, 4.0, 11.0, 0.4, math.radians(-45.0))
    across = OrientedRect(1.5, 1.5, 0.4, 0.4, math.radians(-45.0))  # in the south-west, off the diagonal
    assert data.count(along) == 8
    assert data.count(across) == 0


def test_progress_note_estimates_mission_time_left():
    from sim.cli.run import mission_time_left

    assert mission_time_left(10, 40, 100.0) == "mission 100 s, ~300 s left"
    assert mission_time_left(40, 40, 400.0) == "mission 400 s, ~0 s left"
    assert mission_time_left(0, 40, 0.0) == "mission 0 s"


def test_sweep_direction_setting_and_flag():
    from sim.cli.run import build_parser, mission_overrides
    from sim.mission.config import ConfigError, MissionConfig, parse_setting

    assert MissionConfig().sweep_direction == 0.0
    assert parse_setting("sweep_direction", "auto") == "auto"
    assert parse_setting("sweep_direction", "45") == 45.0
    with pytest.raises(ConfigError, match="--sweep-direction"):
        parse_setting("sweep_direction", "diagonal")
    with pytest.raises(ConfigError, match="--sweep-direction"):
        MissionConfig(sweep_direction=math.inf)
    args = build_parser().parse_args(["--strategy", "lawnmower", "--sweep-direction", "auto"])
    assert mission_overrides(args)["sweep_direction"] == "auto"
    assert MissionConfig(sweep_direction="auto").to_dict()["sweep_direction"] == "auto"


def test_a_yawed_image_selects_its_turned_region():
    from sim.core.capture import Capture, pixels_inside
    from sim.core.field import Field
    from sim.world.render import image_to_field_matrix

    field = Field("flat", np.zeros((300, 400, 3), np.uint8), np.zeros((300, 400), np.uint8), 0.01)
    camera = CameraModel(image_width_px=48, image_height_px=36)
    pose = Pose(2.0, 1.5, camera.altitude_for_gsd(0.05), math.radians(35.0))
    labels = np.zeros((36, 48), np.uint8)
    cap = Capture(np.zeros((36, 48, 3), np.uint8), labels, pose, 0.05, image_to_field_matrix(field, camera, pose))
    region = footprint(camera, pose)
    assert pixels_inside(cap, field, region).all()
    # the half of the footprint along +u (image right) is the right half of the image
    right = OrientedRect(*(np.array(pose.position[:2]) + 0.6 * np.array(region.axes[0])), 1.2, 1.8, pose.yaw)
    mask = pixels_inside(cap, field, right)
    assert mask[:, 24:].all() and not mask[:, :24].any()


@pytest.mark.slow
def test_a_mission_flies_along_the_direction_with_descents():
    """Flown: coverage along 30 degrees, a descent at every region (an outside policy), every image at
    the sweep's yaw, the whole field observed, and the descents' regions turned with them."""
    from planner.decision import Decision
    from sim.mission.conductor import Mission
    from sim.mission.config import MissionConfig
    from sim.mission.results import MissionSummary

    config = MissionConfig(strategy="adaptive", field="synthetic:3:16x10", init_field="synthetic:4:16x10",
                           gsd_levels_cm=(1.5, 3.0), compute_time_s=0.05, sweep_direction=30.0)
    mission = Mission(config)
    obs = mission.reset()
    assert isinstance(obs.region, OrientedRect) and obs.region.angle == pytest.approx(math.radians(30.0))
    low = config.levels.altitudes_m[0]
    while not obs.done:
        obs = mission.step(Decision(True, low, {"reason": "test"})).observation
    mission.close()
    result = mission.result()
    summary = MissionSummary.from_result(result)
    assert summary.status == "completed" and summary.sweep_direction_deg == 30.0
    assert len(result.descents) == summary.images_per_gsd["3.00"] >= 2
    # the flight settles on position, not yaw: the first image, after the turn on take-off, is 0.8 degrees off
    assert all(abs(math.degrees(r.pose.yaw) - 30.0) < 1.0 for r in result.images)
    assert summary.observed_fraction == pytest.approx(1.0, abs=1e-3)


def test_oriented_count_sees_only_ground_inside_the_field():
    # DataMask.everywhere is one cell reaching past the field's short side: a footprint just south of
    # the field, turned, holds no data
    data = DataMask.everywhere(16.0, 10.0)
    assert data.count(OrientedRect(7.0, -4.8, 7.2, 5.4, math.radians(30.0))) == 0
    assert data.count(OrientedRect(7.0, -1.0, 7.2, 5.4, math.radians(30.0))) == 1
