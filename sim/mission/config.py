"""What defines a mission: strategy, fields, levels, renderer, seed, compute time, weights.

Validated on construction, before anything is loaded, flown or written; each error names the
command-line option it comes from. What needs a field (the eval region inside it, the size of
its coverage plan) is checked by check_field / check_eval_region as soon as the field is loaded,
before the network, the world or the flight.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

from planner.altitudes import DEFAULT_GSD_LEVELS_CM, altitude_levels
from planner.coverage import grid_counts
from planner.strategies import STRATEGY_NAMES
from sim.core.camera import CameraModel
from sim.core.field import Field
from sim.flight.profiles import DEFAULT_PROFILE, VehicleProfile, load_profile
from sim.flight.sensors import SensorNoise
from sim.flight.trajectory import TrajectoryLimits
from sim.flight.wind import WindParams
from sim.world.field_io import MAX_SEED

DEFAULT_INIT_FIELD_SPEC = "synthetic:1"
NOMINAL_COMPUTE_S = 0.1
"""Per-image compute time assumed when pricing a descent under --compute-time measured."""
MAX_WIND_MPS = 30.0
"""Beyond the vehicle's reach by far (missions complete up to W20 = 12 m/s: sim.flight.wind_envelope)."""
SENSOR_NOISE = ("none", "rtk")
MAX_PLAN_WAYPOINTS = 100_000
"""Most waypoints of one coverage plan. 100,000 lawnmower stops at 1 cm/px cover about 1.5 km²
and take days of simulated flight; a larger plan is a field too large for one mission (or a gsd_m
in the wrong unit), and building it would take minutes and gigabytes before take-off."""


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
    vehicle: str = DEFAULT_PROFILE  # a vehicle profile name or file (sim.flight.profiles)
    wind_mps: float = 0.0  # W20 mean wind with Dryden gusts (sim.flight.wind); 0: calm
    wind_from_deg: float = 270.0  # where the wind comes from, clockwise from north
    sensor_noise: str = "none"  # noise on the state the controller sees: none | rtk
    map_cell_m: float | None = 0.01
    telemetry_rate_hz: float = 20.0
    cache_dir: Path | None = None
    eval_region_m: tuple[float, float, float, float] | None = None  # x0, y0, x1, y1: also score this part
    price_scale: float = 1.0  # multiplies the price of time derived from the init field

    def __post_init__(self) -> None:
        self._check_options()
        self._check_levels()

    @cached_property
    def profile(self) -> VehicleProfile:
        """The vehicle and its trajectory limits (errors name --vehicle)."""
        try:
            return load_profile(self.vehicle)
        except (ValueError, FileNotFoundError) as exc:
            raise type(exc)(str(exc) if str(exc).startswith("--vehicle") else f"--vehicle: {exc}") from None

    @property
    def limits(self) -> TrajectoryLimits:
        return self.profile.limits

    def wind(self) -> WindParams | None:
        """The flight's wind (seeded by --seed), None when calm."""
        if self.wind_mps == 0:
            return None
        return WindParams(mean_speed_mps=self.wind_mps, direction_deg=self.wind_from_deg, seed=self.seed)

    def noise(self) -> SensorNoise | None:
        """The controller's sensor noise (seeded by --seed), None for none."""
        return SensorNoise.rtk(seed=self.seed + 1) if self.sensor_noise == "rtk" else None

    def _check_options(self) -> None:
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
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed <= MAX_SEED:
            raise ValueError(f"--seed: expected an integer 0 .. {MAX_SEED}, got {self.seed!r}")
        if not (isinstance(self.wind_mps, (int, float)) and math.isfinite(self.wind_mps) and 0 <= self.wind_mps <= MAX_WIND_MPS):
            raise ValueError(f"--wind: expected a mean wind of 0 .. {MAX_WIND_MPS:g} m/s, got {self.wind_mps!r}")
        if not (isinstance(self.wind_from_deg, (int, float)) and math.isfinite(self.wind_from_deg)):
            raise ValueError(f"--wind: expected a direction in degrees, got {self.wind_from_deg!r}")
        if self.sensor_noise not in SENSOR_NOISE:
            raise ValueError(f"--sensor-noise: expected one of {', '.join(SENSOR_NOISE)}, got {self.sensor_noise!r}")
        self.profile  # noqa: B018 - loads and checks the vehicle profile now

    def _check_levels(self) -> None:
        """--gsd-levels and --gsd, in the options' own words (the planner's messages name its arguments)."""
        levels = list(self.gsd_levels_cm)
        if not levels:
            raise ValueError("--gsd-levels: expected at least one GSD level (cm/px), got none")
        for g in levels:
            if isinstance(g, bool) or not isinstance(g, (int, float)) or not (math.isfinite(g) and g > 0):
                raise ValueError(f"--gsd-levels: level {g!r} must be a finite GSD > 0 cm/px")
        ordered = sorted(levels)
        for a, b in zip(ordered, ordered[1:]):
            if b - a <= 1e-9:
                raise ValueError(f"--gsd-levels: level {a:g} cm/px is given more than once")
        try:
            altitude_levels(self.camera, levels)
        except ValueError as exc:
            raise ValueError(f"--gsd-levels: {exc}") from None
        gsd = self.lawnmower_gsd_cm
        if gsd is None:
            return
        if isinstance(gsd, bool) or not isinstance(gsd, (int, float)) or not (math.isfinite(gsd) and gsd > 0):
            raise ValueError(f"--gsd: expected a finite GSD > 0 cm/px, got {gsd!r}")
        try:
            altitude_levels(self.camera, [gsd])
        except ValueError as exc:
            raise ValueError(f"--gsd: {exc}") from None

    def check_field(self, field: Field, role: str, altitude_m: float) -> None:
        """As soon as a field is loaded: it has data to map, and its coverage plan at altitude_m
        stays within MAX_PLAN_WAYPOINTS (counted from the field's extent and the footprint,
        before any plan is built). role names the option ("--field", "--init-field")."""
        from sim.flight.simulator import CAPTURE_TOLERANCE_M  # loads PyBullet: only once a field is loaded

        box = field.data_mask.bounds
        if box is None:
            raise ValueError(f"{role} {field.name}: the field has no data to map (every label is 255, no-data)")
        fw, fh = self.camera.footprint(altitude_m)
        spacing = (fw - 2.0 * CAPTURE_TOLERANCE_M, fh - 2.0 * CAPTURE_TOLERANCE_M)
        if min(spacing) <= 0:
            return  # the planner refuses such a footprint with its own message
        count = grid_counts(box.width, spacing[0]) * grid_counts(box.height, spacing[1])
        if count > MAX_PLAN_WAYPOINTS:
            gsd_cm = 100.0 * self.camera.gsd(altitude_m)
            raise ValueError(
                f"{role} {field.name}: covering its {box.width:g} m x {box.height:g} m at {gsd_cm:g} cm/px "
                f"({altitude_m:.2f} m) takes {count:,} waypoints, above the limit of {MAX_PLAN_WAYPOINTS:,} per plan; "
                "use a smaller field or coarser GSD levels")

    def check_eval_region(self, field: Field) -> None:
        """--eval-region must lie inside the mission field (within half a field pixel)."""
        if self.eval_region_m is None:
            return
        x0, y0, x1, y1 = self.eval_region_m
        tol = 0.5 * field.gsd_m
        if x0 < -tol or y0 < -tol or x1 > field.width_m + tol or y1 > field.height_m + tol:
            given = ",".join(f"{v:g}" for v in self.eval_region_m)
            raise ValueError(
                f"--eval-region {given}: reaches outside the field {field.name}, which covers x 0 .. {field.width_m:g} m "
                f"and y 0 .. {field.height_m:g} m (X0,Y0,X1,Y1 in metres from its south-west corner)")

    @property
    def field_spec(self) -> str:
        return self.field if self.field is not None else f"synthetic:{self.seed}"

    @property
    def adaptive(self) -> bool:
        """Whether the strategy makes decisions (everything but the lawnmower)."""
        return self.strategy != "lawnmower"
