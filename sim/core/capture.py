"""What one camera shot returns: the image, its ground truth and where its pixels lie in the field."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.core.field import RGB_BANDS, Field
from sim.core.geometry import OrientedRect, Rect
from sim.core.pose import Pose


@dataclass(frozen=True, eq=False)
class Capture:
    """One nadir image taken at `pose`.

    rgb: H x W x 3 uint8, rendered by PyBullet at the camera's true pose.
    labels: H x W uint8 ground truth from the same pose (0 soil, 1 crop, 2 weed, 255 outside
        the field); never blended at class borders.
    image_to_field: 3x3 homography from image pixels (u, v, 1) to field pixels (continuous
        convention, see sim.core.camera and sim.core.field).
    gsd_m: metres per pixel on the ground at this altitude.
    time_s: simulation time of the shot (0 where nothing is flown).
    bands: what the three image channels hold (the field's bands).
    """

    rgb: np.ndarray
    labels: np.ndarray
    pose: Pose
    gsd_m: float
    image_to_field: np.ndarray
    time_s: float = 0.0
    bands: tuple[str, ...] = RGB_BANDS


def ground_mask(field: Field, image_to_field: np.ndarray, width: int, height: int,
                rect: Rect | OrientedRect) -> np.ndarray:
    """height x width bool mask of image pixels whose centre projects inside `rect` (world metres,
    half-open; an OrientedRect for a region flown at a yaw)."""
    a = field.pixel_to_world_matrix() @ np.asarray(image_to_field, dtype=np.float64)
    u = np.arange(width, dtype=np.float64) + 0.5
    v = np.arange(height, dtype=np.float64) + 0.5
    # nadir: the map is affine, so x and y are sums of a row term and a column term
    x = a[0, 0] * u[None, :] + a[0, 1] * v[:, None] + a[0, 2]
    y = a[1, 0] * u[None, :] + a[1, 1] * v[:, None] + a[1, 2]
    return rect.inside(x, y)


def pixels_inside(capture: Capture, field: Field, rect: Rect | OrientedRect) -> np.ndarray:
    """H x W bool mask of a capture's pixels whose centre projects inside `rect` (world metres)."""
    h, w = capture.labels.shape
    return ground_mask(field, capture.image_to_field, w, h, rect)
