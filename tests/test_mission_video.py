"""The mission video: frames, holds at captures, panels, the map thumbnail; the H.264 writer."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pybullet as p
import pytest

from perception.field_map import FieldMap
from sim.core.capture import Capture
from sim.core.field import Field
from sim.core.pose import Pose
from sim.mission.mission_video import CAPTURE_HOLD_FRAMES, FRAME_SIZE, PANEL_H, PANEL_W, MissionVideo
from sim.mission.video import VideoWriter

av = pytest.importorskip("av")


def _frames(path) -> list[np.ndarray]:
    with av.open(str(path)) as container:
        return [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]


def _field() -> Field:
    rng = np.random.default_rng(0)
    labels = rng.integers(0, 3, (200, 300), dtype=np.uint8)
    labels[:, :20] = 255  # no data
    return Field(name="test", rgb=rng.integers(0, 256, (200, 300, 3), dtype=np.uint8), labels=labels, gsd_m=0.05)


def test_writer_repeats_frames(tmp_path) -> None:
    path = tmp_path / "v.mp4"
    writer = VideoWriter(path, (64, 48), fps=10)
    for value, repeat in ((0, 1), (120, 3), (240, 1)):
        writer.add(np.full((48, 64, 3), value, np.uint8), repeat=repeat)
    writer.close()
    frames = _frames(path)
    assert writer.frames == 5 and len(frames) == 5
    assert [int(round(f.mean() / 120)) for f in frames] == [0, 1, 1, 1, 2]


@pytest.mark.parametrize("with_client", [False, True])
def test_mission_video_frames_and_panels(tmp_path, with_client) -> None:
    field = _field()
    fmap = FieldMap.for_field(field)
    client = p.connect(p.DIRECT) if with_client else -1  # TinyRenderer, an empty scene: the sky colour
    try:
        path = tmp_path / "mission.mp4"
        video = MissionVideo(path, fps=10, frame_period_s=1.0)
        video.on_start(client, field, fmap, "test mission")
        samples = np.arange(0.0, 3.05, 0.1)  # telemetry at 10 Hz for 3 s: frames at t = 0, 1, 2, 3
        for t in samples:
            video.on_flight_sample(float(t), (1.0 + t, 2.0, 10.0), (0.0, 0.0, 0.0, 1.0))
        # a capture: the map fills in, the onboard and segmentation panels show it
        fmap.labels[:100, :150] = 1
        rgb = np.zeros((360, 480, 3), np.uint8)
        rgb[:, :, 1] = 200
        prediction = np.ones((360, 480), np.uint8)
        capture = Capture(rgb=rgb, labels=prediction, pose=Pose(3.0, 2.0, 10.0, 0.0), gsd_m=0.02, image_to_field=np.eye(3), time_s=3.1)
        record = SimpleNamespace(gsd_cm=2.0, kind="coverage", sigma=0.5, miou=0.9, time_s=3.1)
        video.on_capture(capture, prediction, fmap, record)
        video.on_flight_sample(4.0, (5.0, 2.0, 10.0), (0.0, 0.0, 0.0, 1.0))
        video.finish()
    finally:
        if with_client:
            p.disconnect(client)
    frames = _frames(path)
    assert len(frames) == 4 + CAPTURE_HOLD_FRAMES + 1
    assert all(f.shape == (FRAME_SIZE[1], FRAME_SIZE[0], 3) for f in frames)
    before, at_capture, after = frames[3], frames[4], frames[-1]
    body = slice(40, PANEL_H - 10)  # below the caption bar
    onboard = at_capture[body, PANEL_W + 100 : 2 * PANEL_W - 100].astype(int)
    assert abs(onboard[..., 1].mean() - 200) < 8 and onboard[..., 0].mean() < 10  # the capture's green
    assert before[body, PANEL_W + 100 : 2 * PANEL_W - 100].mean() < 5  # nothing captured yet: black
    # the capture is held: the same picture encoded twice (lossy: the second refines the first)
    assert np.abs(at_capture.astype(int) - frames[5]).mean() < 1.5
    chase = after[body, 50:PANEL_W - 50].astype(int)
    if with_client:
        assert chase.mean() > 100  # the rendered (sky) view
    else:
        assert chase.mean() < 5
    # the fused map panel: crop (green) where the capture was fused, more of it than before
    def green(frame):
        m = frame[PANEL_H + 40 :, PANEL_W:].astype(int)
        return np.mean((m[..., 1] > 150) & (m[..., 0] < 100))
    assert green(after) > green(before) + 0.05


def test_bad_frame_period(tmp_path) -> None:
    with pytest.raises(ValueError, match="frame_period_s"):
        MissionVideo(tmp_path / "x.mp4", frame_period_s=0.0)
