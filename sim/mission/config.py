"""What defines a mission: strategy, fields, levels, renderer, seed, compute time, weights.

Validated on construction, before anything is loaded, flown or written; each error names the
command-line option it comes from.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from planner.altitudes import DEFAULT_GSD_LEVELS_CM
from planner.strategies import STRATEGY_NAMES
from sim.core.camera import CameraModel
from sim.flight.trajectory import TrajectoryLimits

DEFAULT_INIT_FIELD_SPEC = "synthetic:1:30x20"
NOMINAL_COMPUTE_S = 0.1
"""Per-image compute time assumed when pricing a descent under --compute-time measured."""


@dataclass(frozen=True)
class MissionConfig:
    """Everything that defines a mission; validated before anything is flown or written."""

    strategy: str = "adaptive"
    field: str | None = None  # None: synthetic:SEED, the embedded default
    init_field: str = DEFAULT_INIT_FIELD_SPEC
    gsd_levels_cm: tuple[float, ...] = DEFAULT_GSD_LEVELS_CM
    lawnmower_gsd_cm: float | None = None  # lawnmower only; None: the highest level
    renderer: str = "auto"
    seed: int = 0
    compute_time_s: float | None = None  # None: measured
    weights: Path | None = None
    camera: CameraModel = CameraModel()
    limits: TrajectoryLimits = TrajectoryLimits()
    map_cell_m: float | None = 0.01
    telemetry_rate_hz: float = 20.0
    cache_dir: Path | None = None
    eval_region_m: tuple[float, float, float, float] | None = None  # x0, y0, x1, y1: also score this part
    price_scale: float = 1.0  # multiplies the price of time derived from the init field

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGY_NAMES:
            raise ValueError(f"--strategy: unknown strategy {self.strategy!r}; expected one of {', '.join(STRATEGY_NAMES)}")
        if self.lawnmower_gsd_cm is not None and self.strategy != "lawnmower":
            raise ValueError("--gsd applies to --strategy lawnmower only (adaptive strategies start at the highest level)")
        if not (math.isfinite(self.price_scale) and self.price_scale >= 0):
            raise ValueError(f"--price-scale: expected a number >= 0, got {self.price_scale!r}")
        if self.eval_region_m is not None:
            x0, y0, x1, y1 = self.eval_region_m
            if not (x1 > x0 and y1 > y0):
                raise ValueError(f"--eval-region: expected X0,Y0,X1,Y1 with X1 > X0 and Y1 > Y0 (metres), got {self.eval_region_m}")
        if self.compute_time_s is not None and not (math.isfinite(self.compute_time_s) and self.compute_time_s >= 0):
            raise ValueError(f"--compute-time: expected 'measured' or seconds >= 0, got {self.compute_time_s!r}")

    @property
    def field_spec(self) -> str:
        return self.field if self.field is not None else f"synthetic:{self.seed}"

    @property
    def adaptive(self) -> bool:
        """Whether the strategy makes decisions (everything but the lawnmower)."""
        return self.strategy != "lawnmower"
