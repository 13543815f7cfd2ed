"""The mission as a video: chase view of the UAV, onboard image, its segmentation, the map filling in.

It is a MissionObserver: the mission calls on_start once, on_flight_sample at the telemetry rate
while flying or hovering, and on_capture after each image is segmented and fused.  A frame is
composed every `frame_period_s` of simulation time (so the video runs faster than real time)
and twice at every capture.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pybullet as p

from perception.field_map import FieldMap
from sim.core.capture import Capture
from sim.core.classes import colourise, label_thumbnail
from sim.core.field import Field
from sim.mission.video import VideoWriter

PANEL_W, PANEL_H = 640, 360
FRAME_SIZE = (2 * PANEL_W, 2 * PANEL_H)


def fit_panel(image: np.ndarray, width: int = PANEL_W, height: int = PANEL_H) -> np.ndarray:
    """Scale an RGB image to fit a panel, letterboxed on black."""
    h, w = image.shape[:2]
    scale = min(width / w, height / h)
    nw, nh = max(1, int(round(w * scale))), max(1, int(round(h * scale)))
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_NEAREST
    resized = cv2.resize(image, (nw, nh), interpolation=interp)
    panel = np.zeros((height, width, 3), dtype=np.uint8)
    y0, x0 = (height - nh) // 2, (width - nw) // 2
    panel[y0:y0 + nh, x0:x0 + nw] = resized
    return panel


def label_panel(panel: np.ndarray, text: str) -> np.ndarray:
    cv2.rectangle(panel, (0, 0), (PANEL_W, 24), (0, 0, 0), thickness=-1)
    cv2.putText(panel, text, (8, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return panel


class MissionVideo:
    """Writes the mission video to `path` (H.264 mp4); finish() closes it, abort() drops it."""

    def __init__(self, path: str | Path, fps: int = 10, frame_period_s: float = 1.0) -> None:
        if not (frame_period_s > 0):
            raise ValueError(f"frame_period_s must be > 0, got {frame_period_s!r}")
        self.writer = VideoWriter(path, FRAME_SIZE, fps=fps)
        self.frame_period_s = float(frame_period_s)
        self._next_t = 0.0
        self._client = -1
        self._field: Field | None = None
        self._onboard = np.zeros((PANEL_H, PANEL_W, 3), np.uint8)
        self._segmented = np.zeros((PANEL_H, PANEL_W, 3), np.uint8)
        self._map: FieldMap | None = None
        self._caption = ""
        self._uav = (0.0, 0.0, 0.0)

    def on_start(self, client: int, field: Field, field_map: FieldMap, caption: str) -> None:
        self._client, self._field, self._map, self._caption = client, field, field_map, caption

    def on_flight_sample(self, t: float, position, quaternion) -> None:
        self._uav = (float(position[0]), float(position[1]), float(position[2]))
        if t + 1e-9 >= self._next_t:
            self._next_t = t + self.frame_period_s
            self._emit(t)

    def on_capture(self, capture: Capture, prediction: np.ndarray, field_map: FieldMap, record) -> None:
        self._map = field_map
        self._onboard = label_panel(fit_panel(capture.rgb), f"onboard  GSD {record.gsd_cm:.2f} cm/px  ({record.kind})")
        overlay = cv2.addWeighted(capture.rgb, 0.35, colourise(prediction), 0.65, 0.0)
        self._segmented = label_panel(fit_panel(overlay), f"ERFNet  sigma {record.sigma:.3f}  image mIoU {record.miou:.3f}")
        for _ in range(2):
            self._emit(record.time_s)

    def _chase_view(self) -> np.ndarray:
        if self._client < 0:
            return np.zeros((PANEL_H, PANEL_W, 3), np.uint8)
        x, y, z = self._uav
        # behind (south of) the UAV and above it, looking down at about 45 degrees past it
        eye = (x - 2.0, y - 8.0, z + 7.0)
        view = p.computeViewMatrix(eye, (x, y + 0.5 * z, 0.3 * z), (0.0, 0.0, 1.0))
        proj = p.computeProjectionMatrixFOV(55.0, PANEL_W / PANEL_H, 0.2, 300.0)
        _, _, rgba, _, _ = p.getCameraImage(
            PANEL_W, PANEL_H, view, proj, flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=self._client,
        )
        return np.ascontiguousarray(np.asarray(rgba, dtype=np.uint8).reshape(PANEL_H, PANEL_W, 4)[:, :, :3])

    def _map_panel(self) -> np.ndarray:
        if self._map is None or self._field is None:
            return np.zeros((PANEL_H, PANEL_W, 3), np.uint8)
        thumb, step = label_thumbnail(self._map.display_labels(), PANEL_W, PANEL_H)
        image = colourise(thumb)
        u, v = self._field.world_to_pixel(self._uav[0], self._uav[1])
        cell = self._map.cell_px * step
        cv2.circle(image, (int(u / cell), int(v / cell)), 5, (255, 255, 0), -1, cv2.LINE_AA)
        return label_panel(fit_panel(image), f"fused map  {100 * self._map.observed_fraction():.0f}% observed")

    def _emit(self, t: float) -> None:
        chase = label_panel(self._chase_view(), f"{self._caption}  t = {t:6.1f} s  alt {self._uav[2]:5.2f} m")
        frame = np.vstack([np.hstack([chase, self._onboard]), np.hstack([self._segmented, self._map_panel()])])
        self.writer.add(frame)

    def finish(self) -> None:
        self.writer.close()

    def abort(self) -> None:
        self.writer.abort()
