"""What one camera shot returns: the image, its ground truth and where its pixels lie in the field."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
    """

    rgb: np.ndarray
    labels: np.ndarray
    pose: Pose
    gsd_m: float
    image_to_field: np.ndarray
    time_s: float = 0.0
