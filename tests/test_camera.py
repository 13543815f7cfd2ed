"""Camera math: GSD, footprint, homographies, yaw, and the GL matrices the renderer is given."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim.core.camera import CameraModel, ground_footprint_polygon, image_axes, image_to_ground
from sim.core.field import Field
from sim.core.pose import Pose
from sim.world.render import (
    clip_planes,
    image_to_field_matrix,
    project_with_gl_matrices,
    to_cv2_inverse_map,
    warp_labels,
    world_to_image,
)

CAM = CameraModel()


def test_gsd_defaults():
    assert CAM.gsd(5.5) == pytest.approx(0.01, abs=1e-12)
    assert CAM.gsd(16.5) == pytest.approx(0.03, abs=1e-12)
    assert CAM.altitude_for_gsd(0.01) == pytest.approx(5.5)
    assert CAM.altitude_for_gsd(0.03) == pytest.approx(16.5)
    w, h = CAM.footprint(5.5)
    assert (w, h) == (pytest.approx(4.8), pytest.approx(3.6))
    assert CAM.focal_px == pytest.approx(550.0)
    assert CAM.fov_vertical_deg == pytest.approx(math.degrees(2 * math.atan(180 / 550)))


@pytest.mark.parametrize("bad", [0.0, -1.0])
def test_bad_altitude_and_gsd_raise(bad):
    with pytest.raises(ValueError, match="altitude"):
        CAM.gsd(bad)
    with pytest.raises(ValueError, match="GSD"):
        CAM.altitude_for_gsd(bad)


def test_bad_camera_model_raises():
    with pytest.raises(ValueError, match="image_width_px"):
        CameraModel(image_width_px=4)
    with pytest.raises(ValueError, match="focal_length_mm"):
        CameraModel(focal_length_mm=0)


def test_image_axes_rotate_with_yaw():
    (rx, ry), (dx, dy) = image_axes(Pose(0, 0, 1, 0.0).yaw)
    assert (rx, ry, dx, dy) == pytest.approx((1, 0, 0, -1))
    (rx, ry), (dx, dy) = image_axes(Pose(0, 0, 1, math.pi / 2).yaw)
    assert (rx, ry, dx, dy) == pytest.approx((0, 1, 1, 0), abs=1e-12)
    for yaw in (0.3, -2.0, 4.0):
        r, d = (np.array(a) for a in image_axes(Pose(0, 0, 1, yaw).yaw))
        assert r @ d == pytest.approx(0, abs=1e-12)
        assert r[0] * d[1] - r[1] * d[0] == pytest.approx(-1.0)  # looking down: right x down = -z (a mirror-free image)


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_homography_round_trip_and_footprint(yaw):
    pose = Pose(3.0, -2.0, 5.5, yaw)
    h = image_to_ground(CAM, pose)
    # principal point -> straight below the camera
    c = h @ np.array([240.0, 180.0, 1.0])
    assert c[:2] == pytest.approx([3.0, -2.0])
    rng = np.random.default_rng(0)
    for u, v in rng.uniform([0, 0], [480, 360], (20, 2)):
        x, y, _ = h @ np.array([u, v, 1.0])
        assert world_to_image(CAM, pose, x, y) == pytest.approx((u, v), abs=1e-9)
    poly = ground_footprint_polygon(CAM, pose)
    sides = np.linalg.norm(np.roll(poly, -1, axis=0) - poly, axis=1)
    assert sides == pytest.approx([4.8, 3.6, 4.8, 3.6])
    # one pixel step right moves one GSD along the image-right axis
    step = h @ np.array([241.0, 180.0, 1.0]) - c
    assert step[:2] == pytest.approx(0.01 * np.array(image_axes(pose.yaw)[0]))


def test_ground_below_camera_raises():
    with pytest.raises(ValueError, match="above the ground"):
        image_to_ground(CAM, Pose(0, 0, 0.0))
    with pytest.raises(ValueError, match="above the ground"):
        clip_planes(Pose(0, 0, -1.0))


@pytest.mark.parametrize("pose", [Pose(1.0, 2.0, 5.5, 0.0), Pose(-3.0, 4.0, 16.5, 1.1), Pose(0.5, 0.5, 2.0, -2.8)])
def test_gl_matrices_agree_with_homography(pose):
    """The view/projection handed to getCameraImage project ground points where the homography says."""
    h = image_to_ground(CAM, pose)
    for u, v in [(0.5, 0.5), (479.5, 0.5), (240.0, 180.0), (100.25, 300.75)]:
        x, y, _ = h @ np.array([u, v, 1.0])
        # PyBullet's matrices are float32: agreement to 1e-3 px
        assert project_with_gl_matrices(CAM, pose, (x, y, 0.0)) == pytest.approx((u, v), abs=1e-3)


def test_image_to_field_matrix_composes_world_to_pixel():
    field = Field("f", np.zeros((300, 400, 3), np.uint8), np.zeros((300, 400), np.uint8), 0.01)
    pose = Pose(2.0, 1.0, 5.5, 0.0)
    m = image_to_field_matrix(field, CAM, pose)
    assert (m @ [240, 180, 1])[:2] == pytest.approx(field.world_to_pixel(2.0, 1.0))
    # north up at yaw 0: image down = field rows down, same scale at GSD = field GSD
    assert m[:2, :2] == pytest.approx(np.eye(2))


def test_cv2_inverse_map_half_pixel_convention():
    # A shift by +1 px in our convention is a shift by +1 in cv2's, identity stays identity.
    assert to_cv2_inverse_map(np.eye(3)) == pytest.approx(np.eye(3)[:2])
    scale2 = np.diag([2.0, 2.0, 1.0])  # image pixel centre (0.5, 0.5) -> field (1.0, 1.0): the corner of 4 pixels
    assert to_cv2_inverse_map(scale2) @ [0, 0, 1] == pytest.approx([0.5, 0.5])
    with pytest.raises(ValueError, match="affine"):
        to_cv2_inverse_map(np.array([[1, 0, 0], [0, 1, 0], [0.1, 0, 1.0]]))


def test_warp_labels_nearest_and_border():
    labels = np.arange(12, dtype=np.uint8).reshape(3, 4)
    # image pixel (col, row) centre (c + .5, r + .5) -> field (c + 1.5, r + .5): one column to the right
    shift = np.array([[1.0, 0, 1.0], [0, 1.0, 0], [0, 0, 1.0]])
    out = warp_labels(labels, shift, 4, 3)
    assert (out[:, :3] == labels[:, 1:]).all()
    assert (out[:, 3] == 255).all()
    # 2x magnification: every field pixel becomes a 2x2 block, never blended
    half = np.diag([0.5, 0.5, 1.0])
    out = warp_labels(labels, half, 8, 6)
    assert (out == np.kron(labels, np.ones((2, 2), np.uint8))).all()
    with pytest.raises(ValueError, match="uint8"):
        warp_labels(labels.astype(np.int32), half, 8, 6)
