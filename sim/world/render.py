"""Renderer selection and nadir camera rendering in PyBullet, plus ground-truth label warping.

Two renderers:
- "egl": PyBullet's EGL plugin (OpenGL, headless; here Mesa llvmpipe).  Hardware texture
  filtering with mipmaps.  The plugin renders on the EGL device that $EGL_VISIBLE_DEVICES
  names (an EGL device index), else on the first one that initialises: an NVIDIA GPU where its
  EGL driver is installed. Nothing here chooses for it (no GPU machine to check a choice on).
- "tiny": PyBullet's built-in TinyRenderer (CPU).  Nearest-neighbour texture sampling without
  mipmaps (hence the LOD textures in sim.world.ground), and it samples each pixel at its corner
  (u - 0.5, v + 0.5) instead of its centre; measured on a coordinate-coded texture, this
  is corrected exactly by shifting the projection's principal point by (-0.5, +0.5) px.
  So that it renders what EGL renders (same network output), the ground binds for it textures
  that carry EGL's bilinear/trilinear filtering of the LOD level at 2-4x finer texels
  (sim.world.ground.nearest_variant; measured with sim.bench.parity).

Lighting is set so that a flat textured ground renders exactly its texture colour: ambient 1,
diffuse 0, specular 0, no shadows (checked numerically in tests/test_render.py).
"""
from __future__ import annotations

import importlib.util
import math
import warnings

import cv2
import numpy as np
import pybullet as p

from sim.core.camera import CameraModel, image_axes, image_to_ground
from sim.core.classes import IGNORE
from sim.core.field import Field
from sim.core.pose import Pose

RENDERERS = ("auto", "egl", "tiny")
# Where each renderer's pixel sample lies relative to our pixel centre, corrected in the projection.
PRINCIPAL_OFFSET_PX = {"egl": (0.0, 0.0), "tiny": (-0.5, 0.5)}
_LIGHT = dict(
    lightDirection=[0.0, 0.0, 1.0],
    lightColor=[1.0, 1.0, 1.0],
    lightAmbientCoeff=1.0,
    lightDiffuseCoeff=0.0,
    lightSpecularCoeff=0.0,
    shadow=0,
)
_NUMPY_WARNED = False


def egl_plugin_path() -> str | None:
    """File of PyBullet's EGL renderer plugin, or None if this PyBullet build has none."""
    spec = importlib.util.find_spec("eglRenderer")  # what pkgutil.get_loader('eglRenderer') finds
    return spec.origin if spec is not None and spec.origin else None


def load_renderer(client: int, requested: str = "auto") -> tuple[str, int | None]:
    """Load the requested renderer into `client`; returns (name actually loaded, plugin id or None).

    "auto" tries EGL and falls back to TinyRenderer with a warning saying why; "egl" raises
    RuntimeError when the plugin cannot load; "tiny" loads nothing.
    """
    if requested not in RENDERERS:
        raise ValueError(f"renderer must be one of {RENDERERS}, got {requested!r}")
    if requested == "tiny":
        return "tiny", None
    path = egl_plugin_path()
    reason = ""
    if path is None:
        reason = "this PyBullet build has no eglRenderer module"
    else:
        plugin = p.loadPlugin(path, "_eglRendererPlugin", physicsClientId=client)
        if plugin >= 0:
            return "egl", plugin
        reason = f"p.loadPlugin({path!r}, '_eglRendererPlugin') failed (no usable EGL device/driver?)"
    if requested == "egl":
        raise RuntimeError(f"EGL renderer requested but unavailable: {reason}")
    warnings.warn(f"EGL renderer unavailable, falling back to TinyRenderer: {reason}", RuntimeWarning, stacklevel=2)
    return "tiny", None


def view_matrix(pose: Pose) -> list[float]:
    """OpenGL view matrix of the nadir camera: eye at the optical centre, up = image-up (-image-down)."""
    _, (dx, dy) = image_axes(pose.yaw)
    return list(
        p.computeViewMatrix(
            cameraEyePosition=[pose.x, pose.y, pose.z],
            cameraTargetPosition=[pose.x, pose.y, pose.z - 1.0],
            cameraUpVector=[-dx, -dy, 0.0],
        )
    )


NEAR_PLANE_M = 0.25  # the camera sits at the vehicle's body origin: clip the vehicle's own visuals


def clip_planes(pose: Pose, ground_z: float = 0.0) -> tuple[float, float]:
    """(near, far) with the ground well inside the depth range at any altitude.

    near is 0.25 m (less only when the camera is lower than 0.5 m) so that the vehicle the camera
    is mounted on (body, gimbal box 5-9 cm below the body origin, landing gear) is never drawn.
    """
    h = pose.z - ground_z
    if h <= 0:
        raise ValueError(f"camera must be above the ground (height {h:.3f} m)")
    return min(NEAR_PLANE_M, 0.5 * h), 2.0 * h + 1.0


def projection_matrix(
    camera: CameraModel, near: float, far: float, principal_offset_px: tuple[float, float] = (0.0, 0.0)
) -> list[float]:
    """OpenGL projection from the vertical FOV and aspect, with the principal point moved by
    principal_offset_px = (du, dv) image pixels (u right, v down)."""
    if not (0 < near < far):
        raise ValueError(f"need 0 < near < far, got near={near!r}, far={far!r}")
    w, h = camera.image_width_px, camera.image_height_px
    proj = list(p.computeProjectionMatrixFOV(camera.fov_vertical_deg, w / h, near, far))
    du, dv = principal_offset_px
    # column-major: x_ndc = P0 * x / -z - P8, y_ndc = P5 * y / -z - P9; u = (x_ndc + 1) w / 2, v = (1 - y_ndc) h / 2
    proj[8] -= 2.0 * du / w
    proj[9] += 2.0 * dv / h
    return proj


def render_rgb(client: int, renderer: str, camera: CameraModel, pose: Pose) -> np.ndarray:
    """H x W x 3 uint8 image of the scene from `pose` with p.getCameraImage (no segmentation mask)."""
    global _NUMPY_WARNED
    if renderer not in PRINCIPAL_OFFSET_PX:
        raise ValueError(f"renderer must be 'egl' or 'tiny', got {renderer!r}")
    w, h = camera.image_width_px, camera.image_height_px
    near, far = clip_planes(pose)
    out = p.getCameraImage(
        w,
        h,
        viewMatrix=view_matrix(pose),
        projectionMatrix=projection_matrix(camera, near, far, PRINCIPAL_OFFSET_PX[renderer]),
        renderer=p.ER_BULLET_HARDWARE_OPENGL if renderer == "egl" else p.ER_TINY_RENDERER,
        flags=p.ER_NO_SEGMENTATION_MASK,
        physicsClientId=client,
        **_LIGHT,
    )
    rgba = out[2]
    if not isinstance(rgba, np.ndarray):
        if not _NUMPY_WARNED and not p.isNumpyEnabled():
            warnings.warn("PyBullet was built without numpy: camera images go through slow Python lists", RuntimeWarning)
            _NUMPY_WARNED = True
        rgba = np.asarray(rgba, dtype=np.uint8)
    return np.ascontiguousarray(rgba.reshape(h, w, 4)[:, :, :3])


def image_to_field_matrix(field: Field, camera: CameraModel, pose: Pose) -> np.ndarray:
    """3x3 homography from image pixels to field pixels (continuous convention)."""
    return field.world_to_pixel_matrix() @ image_to_ground(camera, pose)


def to_cv2_inverse_map(image_to_src: np.ndarray) -> np.ndarray:
    """2x3 cv2 inverse map from a homography in our +0.5 pixel-centre convention.

    cv2 puts pixel centres at integers: src_cv = T(-0.5) @ H @ T(+0.5) @ dst_cv.
    """
    shift = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, 0.5], [0.0, 0.0, 1.0]])
    unshift = np.array([[1.0, 0.0, -0.5], [0.0, 1.0, -0.5], [0.0, 0.0, 1.0]])
    m = unshift @ np.asarray(image_to_src, dtype=float) @ shift
    if not np.allclose(m[2], [0.0, 0.0, 1.0]):
        raise ValueError("image_to_src must be affine (last row 0 0 1) for cv2.warpAffine")
    return m[:2]


def warp_labels(labels: np.ndarray, image_to_field: np.ndarray, width_px: int, height_px: int) -> np.ndarray:
    """Nearest-neighbour ground-truth labels of an image; 255 (IGNORE) outside the field."""
    if labels.ndim != 2 or labels.dtype != np.uint8:
        raise ValueError(f"labels must be H x W uint8, got {labels.shape} {labels.dtype}")
    if max(labels.shape) >= 32767:
        raise ValueError(f"labels of {labels.shape} px exceed cv2.warpAffine's 32767 px limit")
    return cv2.warpAffine(
        labels,
        to_cv2_inverse_map(image_to_field),
        (int(width_px), int(height_px)),
        flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=IGNORE,
    )


def world_to_image(camera: CameraModel, pose: Pose, x: float, y: float) -> tuple[float, float]:
    """Continuous image pixel (u, v) where the ground point (x, y) appears (inverse homography)."""
    uvw = np.linalg.solve(image_to_ground(camera, pose), np.array([x, y, 1.0]))
    return float(uvw[0] / uvw[2]), float(uvw[1] / uvw[2])


def _ndc_to_pixel(camera: CameraModel, ndc_x: float, ndc_y: float) -> tuple[float, float]:
    return 0.5 * (ndc_x + 1.0) * camera.image_width_px, 0.5 * (1.0 - ndc_y) * camera.image_height_px


def project_with_gl_matrices(camera: CameraModel, pose: Pose, point_xyz: tuple[float, float, float]) -> tuple[float, float]:
    """Pixel (u, v) of a 3D point through the same view/projection matrices the renderer gets
    (without the renderer's sample-offset correction); used to check the matrices against the
    homography."""
    near, far = clip_planes(pose)
    v = np.array(view_matrix(pose)).reshape(4, 4).T
    pr = np.array(projection_matrix(camera, near, far)).reshape(4, 4).T
    clip = pr @ v @ np.array([*point_xyz, 1.0])
    if not math.isfinite(clip[3]) or clip[3] <= 0:
        raise ValueError(f"point {point_xyz} is behind the camera")
    return _ndc_to_pixel(camera, clip[0] / clip[3], clip[1] / clip[3])
