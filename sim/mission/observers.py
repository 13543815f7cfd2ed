"""Observers of a mission: they watch it as it flies and own the outputs they make.

The conductor calls on_start once per flight, on_flight_sample at the telemetry rate while flying
or hovering, on_capture after each image is segmented and fused; the output set (sim.mission.
output_set) calls on_finish(result, folder) once the mission is over, when each observer writes
its own files into the folder being staged, and on_abort when the run fails or is interrupted, so
that nothing partial is left. The mission video (sim.mission.mission_video), the figures and the
telemetry files are observers; the conductor knows none of them.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from perception.field_map import FieldMap
from sim.core.capture import Capture
from sim.core.classes import label_thumbnail
from sim.core.field import Field
from sim.mission.records import ImageRecord, MissionResult


class MissionObserver:
    """Does nothing at every call: an observer overrides what it needs."""

    def on_start(self, client: int, field: Field, field_map: FieldMap, caption: str) -> None:
        pass

    def on_flight_sample(self, t: float, position: tuple[float, float, float], quaternion: tuple) -> None:
        pass

    def on_capture(self, capture: Capture, prediction: np.ndarray, field_map: FieldMap, record: ImageRecord) -> None:
        pass

    def outputs(self) -> tuple[str, ...]:
        """The file names it writes into the output folder."""
        return ()

    def on_finish(self, result: MissionResult, folder: Path | None) -> None:
        pass

    def on_abort(self) -> None:
        pass


def title_of(result: MissionResult) -> str:
    """The figures' title: strategy, field, field mIoU (and the objective's score where it is another), time."""
    from sim.core.objective import OBJECTIVE_NAMES

    objective = result.config.objective
    score = "" if objective == "miou" else f", {OBJECTIVE_NAMES[objective]} {result.scores['objective']:.3f}"
    return (f"{result.config.strategy} on {result.field.name}: mIoU {result.scores['miou']:.3f}{score}, "
            f"{result.flight.time_s:.0f} s")


class MissionFigures(MissionObserver):
    """trajectory.png (the flown 3D path, captures coloured by GSD), map.png (the fused map beside
    the truth) and map.npz (their thumbnails, for the sweeps' mask figures)."""

    TRAJECTORY, MAP, MAP_THUMBNAILS = "trajectory.png", "map.png", "map.npz"
    FILES = (TRAJECTORY, MAP, MAP_THUMBNAILS)
    MAP_PNG_PX = 800  # map.png's panels are ~650 px wide: keeps every shown pixel, halves matplotlib's resampling
    MAP_NPZ_PX = 1600

    def outputs(self) -> tuple[str, ...]:
        return self.FILES

    def on_finish(self, result: MissionResult, folder: Path | None) -> None:
        if folder is None:
            return
        from sim.mission.plots import plot_map, plot_trajectory  # matplotlib: 0.35 s of import, not before take-off

        field, fmap = result.field, result.field_map
        size_m = (field.width_m, field.height_m)
        positions = result.flight.telemetry.arrays()["position"].reshape(-1, 3)
        caps = np.array([r.pose.position for r in result.images]).reshape(-1, 3)
        gsd = np.array([r.gsd_cm for r in result.images])
        title = title_of(result)
        trajectory, map_png, map_npz = (folder / name for name in (self.TRAJECTORY, self.MAP, self.MAP_THUMBNAILS))
        plot_trajectory(trajectory, positions, caps, gsd, size_m, title)
        truth = fmap.truth_of(field)

        def thumbnails(size: int) -> tuple[np.ndarray, np.ndarray]:
            return fmap.display_thumbnail(size, size)[0], label_thumbnail(truth, size, size)[0]

        plot_map(map_png, *thumbnails(self.MAP_PNG_PX), title, size_m)
        fused, truth_shown = thumbnails(self.MAP_NPZ_PX)
        np.savez_compressed(map_npz, fused=fused, truth=truth_shown)


class TelemetryFiles(MissionObserver):
    """telemetry.npz and telemetry.csv: the flight's fixed-rate samples (sim.flight.telemetry)."""

    ARRAYS, TABLE = "telemetry.npz", "telemetry.csv"
    FILES = (ARRAYS, TABLE)

    def outputs(self) -> tuple[str, ...]:
        return self.FILES

    def on_finish(self, result: MissionResult, folder: Path | None) -> None:
        if folder is None:
            return
        result.flight.telemetry.save_npz(folder / self.ARRAYS)
        result.flight.telemetry.save_csv(folder / self.TABLE)
