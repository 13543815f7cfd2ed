"""Offline initialisation of the decision function on a field with ground truth.

Pure orchestration: the conductor injects `observe(waypoints, gsd_m) -> (sigma, miou)`, which
renders and segments the given plan's images and returns the semantic (vegetation) ratio and
mIoU of the *region* those images cover, at that GSD (m/px).  For every h_max region of the
initialisation field this module observes the region once at h_max (a one-waypoint plan) and
once per lower level with the descent plan over its footprint, and records the O and I rows.

An mIoU may be NaN (the conductor's choice for a region without labelled pixels); such a
region still gives O rows but no I rows.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from planner.altitudes import AltitudeLevels
from planner.coverage import descent_plan
from sim.core.datamask import DataMask
from sim.core.geometry import Rect
from sim.core.pose import Pose

ObserveFn = Callable[[list[Pose], float], tuple[float, float]]
FORMAT_VERSION = 1


@dataclass(frozen=True)
class RegionRecord:
    """One h_max region: its waypoint and the (sigma, mIoU) seen at every level, finest first."""

    index: int
    x: float
    y: float
    altitudes_m: tuple[float, ...]
    sigma: tuple[float, ...]
    miou: tuple[float, ...]


@dataclass
class InitialisationData:
    """The O and I sets of one initialisation run, plus per-region records and what produced them."""

    gsd_levels_cm: tuple[float, ...]
    altitudes_m: tuple[float, ...]
    regions: list[RegionRecord]
    meta: dict = field(default_factory=dict)

    @property
    def h_max(self) -> float:
        return self.altitudes_m[-1]

    def o_rows(self) -> np.ndarray:
        """n x 3: (dsigma, dh, sigma_hmax) for every region and lower level."""
        rows = [
            (r.sigma[-1] - r.sigma[k], r.altitudes_m[-1] - r.altitudes_m[k], r.sigma[-1])
            for r in self.regions
            for k in range(len(r.altitudes_m) - 1)
        ]
        return np.array(rows, dtype=float).reshape(-1, 3)

    def i_rows(self) -> np.ndarray:
        """m x 2: (dsigma, dmIoU) for every region and lower level with finite mIoUs."""
        rows = [
            (r.sigma[-1] - r.sigma[k], r.miou[-1] - r.miou[k])
            for r in self.regions
            for k in range(len(r.altitudes_m) - 1)
            if math.isfinite(r.miou[-1]) and math.isfinite(r.miou[k])
        ]
        return np.array(rows, dtype=float).reshape(-1, 2)

    def miou_at(self, level_index: int) -> np.ndarray:
        """mIoU of every region at one level (index into altitudes_m)."""
        return np.array([r.miou[level_index] for r in self.regions], dtype=float)

    def sigma_at(self, level_index: int) -> np.ndarray:
        return np.array([r.sigma[level_index] for r in self.regions], dtype=float)

    def to_json(self) -> str:
        payload = {
            "format_version": FORMAT_VERSION,
            "gsd_levels_cm": list(self.gsd_levels_cm),
            "altitudes_m": list(self.altitudes_m),
            "meta": self.meta,
            "regions": [
                {**asdict(r), "miou": [None if not math.isfinite(m) else m for m in r.miou]} for r in self.regions
            ],
        }
        return json.dumps(payload, indent=1)

    @classmethod
    def from_json(cls, text: str, source: str = "<string>") -> "InitialisationData":
        try:
            payload = json.loads(text)
            if payload.get("format_version") != FORMAT_VERSION:
                raise ValueError(f"format_version {payload.get('format_version')!r}, expected {FORMAT_VERSION}")
            levels = tuple(float(g) for g in payload["gsd_levels_cm"])
            alts = tuple(float(h) for h in payload["altitudes_m"])
            regions = [
                RegionRecord(
                    index=int(r["index"]),
                    x=float(r["x"]),
                    y=float(r["y"]),
                    altitudes_m=tuple(float(h) for h in r["altitudes_m"]),
                    sigma=tuple(float(s) for s in r["sigma"]),
                    miou=tuple(float("nan") if m is None else float(m) for m in r["miou"]),
                )
                for r in payload["regions"]
            ]
            meta = dict(payload.get("meta", {}))
        except (KeyError, TypeError, ValueError, json.JSONDecodeError) as exc:
            raise ValueError(f"initialisation data {source}: not a valid InitialisationData JSON ({exc})") from exc
        return cls(gsd_levels_cm=levels, altitudes_m=alts, regions=regions, meta=meta)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(self.to_json())

    @classmethod
    def load(cls, path: str | Path) -> "InitialisationData":
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"initialisation data file {p} does not exist")
        return cls.from_json(p.read_text(), source=str(p))


def _checked(result: tuple[float, float], what: str) -> tuple[float, float]:
    try:
        sigma, miou = (float(v) for v in result)
    except (TypeError, ValueError):
        raise ValueError(f"observe() for {what} must return (sigma, miou), got {result!r}") from None
    if not (0.0 <= sigma <= 1.0):
        raise ValueError(f"observe() for {what}: sigma must be in [0, 1], got {sigma!r}")
    if math.isfinite(miou) and not (0.0 <= miou <= 1.0):
        raise ValueError(f"observe() for {what}: miou must be in [0, 1] or NaN, got {miou!r}")
    return sigma, miou


def initialise(
    levels: AltitudeLevels,
    plan: list[Pose],
    observe: ObserveFn,
    within: Rect,
    data: DataMask | None = None,
    meta: dict | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> InitialisationData:
    """Observe every h_max region of the init field at every level and collect O, I and per-region records.

    plan: the init field's coverage plan at h_max (one region per waypoint); within and data: the
    field's extent and data mask, which clip the descent plans as in a mission.
    `observe` gets the plan at each level (gsd in m/px): [w_i] at h_max, then the descent plan
    over w_i's footprint at each lower level.  `progress(done, total)` is called per region.
    """
    if len(levels) < 2:
        raise ValueError(f"initialisation needs at least two GSD levels, got {levels.gsd_cm}")
    if not plan:
        raise ValueError("initialisation needs at least one h_max waypoint, got an empty plan")
    camera = levels.camera
    regions: list[RegionRecord] = []
    for i, w in enumerate(plan):
        sigmas, mious = [], []
        for h, g in zip(levels.altitudes_m, levels.gsd_cm):
            sub = [w] if h == levels.h_max else descent_plan(camera, w, h, within=within, data=data)
            s, m = _checked(observe(sub, g / 100.0), f"region {i} at {g} cm/px")
            sigmas.append(s)
            mious.append(m)
        regions.append(RegionRecord(i, w.x, w.y, tuple(levels.altitudes_m), tuple(sigmas), tuple(mious)))
        if progress is not None:
            progress(i + 1, len(plan))
    info = {"field_width_m": within.width, "field_height_m": within.height, "camera": asdict(camera)}
    info.update(meta or {})
    return InitialisationData(tuple(levels.gsd_cm), tuple(levels.altitudes_m), regions, info)
