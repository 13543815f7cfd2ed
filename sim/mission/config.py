"""What defines a mission: one configuration, one table of its settings, checked once.

Every setting is a field of MissionConfig declared with setting(): its default, what it means,
how it is checked and how text becomes its value. The command line (sim.cli.run) and the
experiment protocols (sim.experiments.protocol) are built from this table, and results.json
records the whole configuration (to_dict). Only the command line turns field names into flags
(flag_of).

Values are checked once, on construction, before anything is loaded, flown or written; a bad
value is a ConfigError naming the field, which the command line words as its flag and a protocol
as its file and key. What needs a loaded field (the eval region inside it, the size of its
coverage plan, a level finer than its pixels) is checked by check_field / check_eval_region as
soon as that field is loaded, before the network, the world or the flight. Derived values (the
altitude levels, the camera, the vehicle profile) are computed once, here, and cached.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Callable

from planner.altitudes import DEFAULT_GSD_LEVELS_CM, AltitudeLevels, altitude_levels
from planner.coverage import grid_counts
from sim.core.camera import CAMERAS, DEFAULT_CAMERA, CameraModel, camera_profile
from sim.core.field import Field
from sim.core.objective import OBJECTIVES
from sim.flight.profiles import DEFAULT_PROFILE, PROFILES, VehicleProfile, load_profile
from sim.flight.sensors import SensorNoise
from sim.flight.trajectory import TrajectoryLimits
from sim.flight.wind import WindParams
from sim.world.field_io import MAX_SEED

DEFAULT_INIT_FIELD_SPEC = "synthetic:1"
NOMINAL_COMPUTE_S = 0.1
"""Per-image compute time assumed when pricing a descent under --compute-time measured."""
MAX_WIND_MPS = 30.0
"""Beyond the vehicle's reach by far (missions complete up to W20 = 12 m/s: python -m sim wind-envelope)."""
SENSOR_NOISE = ("none", "rtk")
RENDERERS = ("auto", "egl", "tiny")
PRECISIONS = ("auto", "fp32", "bf16")
CONTEXT_PASSES = ("weights", "off")  # perception.context_pass.SETTINGS (not imported: it loads torch)
DEVICES = ("auto", "cpu", "cuda")
FUSIONS = ("finest", "bayes")
MAX_PLAN_WAYPOINTS = 100_000
"""Most waypoints of one coverage plan. 100,000 lawnmower stops at 1 cm/px cover about 1.5 km²
and take days of simulated flight; a larger plan is a field too large for one mission (or a gsd_m
in the wrong unit), and building it would take minutes and gigabytes before take-off."""
_UNIT_SUFFIXES = ("_cm", "_m", "_s", "_mps", "_deg", "_hz")


class ConfigError(ValueError):
    """A bad setting: which field, and what is wrong with its value. str() words it as the
    command line does (the flag); a protocol words it with its file and key (field, detail)."""

    def __init__(self, field: str, detail: str) -> None:
        self.field = field
        self.detail = detail
        super().__init__(f"{flag_of(field)}: {detail}")


@dataclass(frozen=True)
class Setting:
    """One row of the settings table: what the field means and how it is checked."""

    help: str
    check: Callable[[Any], Any]  # value -> normalised value; ValueError(detail) when bad
    parse: Callable[[str], Any] = str  # command-line text -> value, before check
    example: Any = None  # a valid value other than the default (a protocol over every field is tested)
    metavar: str | None = None
    flag: str | None = None  # default: derived from the field's name (flag_of)


def setting(default: Any, **kw: Any) -> Any:
    return dataclasses.field(default=default, metadata={"setting": Setting(**kw)})


def settings() -> dict[str, Setting]:
    """The table: every MissionConfig field and its Setting, in declaration order."""
    return {f.name: f.metadata["setting"] for f in dataclasses.fields(MissionConfig)}


def parse_setting(name: str, text: str) -> Any:
    """A setting's value from command-line text, checked (ConfigError naming the field when bad)."""
    table = settings()
    if name not in table:
        raise ValueError(f"unknown mission setting {name!r}")
    try:
        return table[name].check(table[name].parse(text))
    except ValueError as exc:
        raise ConfigError(name, str(exc)) from None


def flag_of(name: str) -> str:
    """The command-line flag of a field: its own flag, else --name without the unit suffix
    (gsd_levels_cm -> --gsd-levels, compute_time_s -> --compute-time)."""
    field = next((f for f in dataclasses.fields(MissionConfig) if f.name == name), None)
    if field is not None and field.metadata["setting"].flag:
        return field.metadata["setting"].flag
    for suffix in _UNIT_SUFFIXES:
        if name.endswith(suffix):
            name = name[: -len(suffix)]
            break
    return "--" + name.replace("_", "-")


# ------------------------------------------------------------------------------ value checks


def _number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)


def _text(v: Any) -> str:
    if not isinstance(v, str) or not v.strip():
        raise ValueError(f"expected a non-empty string, got {v!r}")
    return v.strip()


def _optional_text(v: Any) -> str | None:
    return None if v is None else _text(v)


def _strategy(v: Any) -> str:
    from planner.registry import spec_of

    spec_of(_text(v))  # unknown: "did you mean"
    return v.strip()


def _levels(v: Any) -> tuple[float, ...]:
    if isinstance(v, (str, bytes)) or not isinstance(v, Sequence) or not v:
        raise ValueError(f"expected at least one GSD level (cm/px), got {v!r}")
    for g in v:
        if not (_number(g) and g > 0):
            raise ValueError(f"level {g!r} must be a finite GSD > 0 cm/px")
    ordered = sorted(float(g) for g in v)
    for a, b in zip(ordered, ordered[1:]):
        if b - a <= 1e-9:
            raise ValueError(f"level {a:g} cm/px is given more than once")
    return tuple(float(g) for g in v)


def _optional_gsd(v: Any) -> float | None:
    if v is None:
        return None
    if not (_number(v) and v > 0):
        raise ValueError(f"expected a finite GSD > 0 cm/px, got {v!r}")
    return float(v)


def _choice(*options: str) -> Callable[[Any], str]:
    def check(v: Any) -> str:
        if v not in options:
            raise ValueError(f"expected one of {', '.join(options)}, got {v!r}")
        return v

    return check


def _seed(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral) or not 0 <= v <= MAX_SEED:
        raise ValueError(f"expected an integer 0 .. {MAX_SEED}, got {v!r}")
    return int(v)


def _optional_seconds(v: Any) -> float | None:
    if v is None:
        return None
    if not (_number(v) and v >= 0):
        raise ValueError(f"expected 'measured' or seconds >= 0, got {v!r}")
    return float(v)


def _optional_path(v: Any) -> Path | None:
    if v is None:
        return None
    if not isinstance(v, (str, Path)) or not str(v).strip():
        raise ValueError(f"expected a file or folder path, got {v!r}")
    return Path(v)


def _camera(v: Any) -> str | CameraModel:
    if isinstance(v, CameraModel):
        return v
    name = _text(v)
    camera_profile(name)  # a known profile
    return name


def _vehicle(v: Any) -> str:
    if isinstance(v, Path):
        return str(v)
    return _text(v)


def _wind(v: Any) -> float:
    if not (_number(v) and 0 <= v <= MAX_WIND_MPS):
        raise ValueError(f"expected a mean wind of 0 .. {MAX_WIND_MPS:g} m/s, got {v!r}")
    return float(v)


def _finite(v: Any) -> float:
    if not _number(v):
        raise ValueError(f"expected a finite number, got {v!r}")
    return float(v)


def _non_negative(v: Any) -> float:
    if not (_number(v) and v >= 0):
        raise ValueError(f"expected a number >= 0, got {v!r}")
    return float(v)


def _positive(v: Any) -> float:
    if not (_number(v) and v > 0):
        raise ValueError(f"expected a finite number > 0, got {v!r}")
    return float(v)


def _optional_positive(v: Any) -> float | None:
    return None if v is None else _positive(v)


def _region(v: Any) -> tuple[float, float, float, float] | None:
    if v is None:
        return None
    if isinstance(v, (str, bytes)) or not isinstance(v, Sequence) or len(v) != 4 or not all(_number(x) for x in v):
        raise ValueError(f"expected four finite numbers X0,Y0,X1,Y1 (metres), got {v!r}")
    x0, y0, x1, y1 = (float(x) for x in v)
    if not (x1 > x0 and y1 > y0):
        raise ValueError(f"expected X0,Y0,X1,Y1 with X1 > X0 and Y1 > Y0 (metres), got {tuple(v)}")
    return x0, y0, x1, y1


def _sweep(v: Any) -> str | float:
    if v == "auto":
        return v
    if not _number(v):
        raise ValueError(f"expected 'auto' (the field's narrowest direction) or degrees counter-clockwise from east, "
                         f"got {v!r}")
    return float(v)


def _options(v: Any) -> tuple[tuple[str, Any], ...]:
    items = v.items() if isinstance(v, Mapping) else v
    try:
        pairs = tuple(sorted((str(k), val) for k, val in items))
    except (TypeError, ValueError):
        raise ValueError(f"expected a mapping of option names to values, got {v!r}") from None
    for key, val in pairs:
        if not key.isidentifier():
            raise ValueError(f"option name {key!r} is not a keyword")
        if not (val is None or isinstance(val, (bool, str)) or _number(val)):
            raise ValueError(f"option {key}: expected a number, a string, true/false or null, got {val!r}")
    return pairs


# ------------------------------------------------------------------------------ command-line text


def parse_levels(text: str) -> tuple[float, ...]:
    """'1,1.5,2' -> (1.0, 1.5, 2.0); what the levels must be is the config's check."""
    try:
        return tuple(float(t) for t in text.split(","))
    except ValueError:
        raise ValueError(f"expected comma-separated GSD levels in cm/px like 1,1.5,2, got {text!r}") from None


def parse_compute_time(text: str) -> float | None:
    """'measured' -> None (hover for the measured compute time), else fixed seconds."""
    if text == "measured":
        return None
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"expected 'measured' or a number of seconds, got {text!r}") from None


def parse_region(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(t) for t in text.split(","))
    except ValueError:
        raise ValueError(f"expected X0,Y0,X1,Y1 in metres, got {text!r}") from None


def parse_sweep(text: str) -> str | float:
    """'auto' -> 'auto', else degrees."""
    if text.strip() == "auto":
        return "auto"
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"expected 'auto' or degrees counter-clockwise from east, got {text!r}") from None


def parse_seed(text: str) -> int:
    try:
        return int(text, 10)
    except ValueError:
        raise ValueError(f"expected an integer 0 .. {MAX_SEED}, got {text!r}") from None


def parse_float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"expected a number, got {text!r}") from None


def parse_options(text: str) -> dict[str, Any]:
    """'ucb_beta=2,min_gain=0.002' -> {"ucb_beta": 2.0, "min_gain": 0.002} (numbers, true/false, text)."""
    out: dict[str, Any] = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"expected KEY=VALUE[,KEY=VALUE...], got {text!r}")
        value = value.strip()
        lowered = value.lower()
        if lowered in ("true", "false"):
            out[key.strip()] = lowered == "true"
        elif lowered in ("none", "null"):
            out[key.strip()] = None
        else:
            try:
                out[key.strip()] = float(value) if any(c in value for c in ".eE") else int(value)
            except ValueError:
                out[key.strip()] = value
    return out


# ------------------------------------------------------------------------------ the configuration


@dataclass(frozen=True)
class MissionConfig:
    """Everything that defines a mission; checked on construction (see the module docstring)."""

    strategy: str = setting("adaptive", check=_strategy, example="adaptive-field",
                            help="path planning strategy (a registered name: planner.strategies)")
    field: str | None = setting(None, check=_optional_text, example="synthetic:7:20x15",
                                help="mission field: a field folder, a WeedMap folder, a reference field's name or "
                                     "synthetic:SEED[:WxH][:PRESET] (default: synthetic:SEED, the embedded default)")
    init_field: str = setting(DEFAULT_INIT_FIELD_SPEC, check=_text, example="synthetic:8:20x15",
                              help=f"labelled field for the offline initialisation (default {DEFAULT_INIT_FIELD_SPEC})")
    gsd_levels_cm: tuple[float, ...] = setting(DEFAULT_GSD_LEVELS_CM, check=_levels, parse=parse_levels,
                                               example=(1.0, 2.0, 3.0), metavar="G1,G2,...",
                                               help="GSD levels in cm/px, comma separated (default 1,1.5,2,2.5,3); "
                                                    "the coarsest is the survey altitude h_max")
    lawnmower_gsd_cm: float | None = setting(None, check=_optional_gsd, parse=parse_float, example=2.0, flag="--gsd",
                                             help="lawnmower only: its GSD in cm/px (default: the coarsest level)")
    renderer: str = setting("auto", check=_choice(*RENDERERS), example="tiny",
                            help="auto (EGL if it loads, else TinyRenderer with a warning), egl or tiny")
    seed: int = setting(0, check=_seed, parse=parse_seed, example=3,
                        help=f"seed of the default field, the GP optimiser, gusts and sensor noise, 0 .. {MAX_SEED}")
    compute_time_s: float | None = setting(None, check=_optional_seconds, parse=parse_compute_time, example=0.05,
                                           metavar="measured|SECONDS",
                                           help="hover time per segmentation / decision: the measured compute "
                                                "(default) or fixed seconds")
    weights: Path | None = setting(None, check=_optional_path, parse=Path, example="assets/erfnet_weights.pt",
                                   help="ERFNet weights (default: the shipped weights for the field's bands)")
    camera: str | CameraModel = setting(DEFAULT_CAMERA, check=_camera, example="rededge-m",
                                        help=f"camera profile: {', '.join(CAMERAS)} (default {DEFAULT_CAMERA})")
    vehicle: str = setting(DEFAULT_PROFILE, check=_vehicle, example="m210",
                           help=f"vehicle profile: {', '.join(PROFILES)} or a profile .json file (default {DEFAULT_PROFILE})")
    wind_mps: float = setting(0.0, check=_wind, parse=parse_float, example=2.0, metavar="SPEED",
                              help="mean wind W20 at 6.1 m in m/s, with Dryden gusts (default 0: calm)")
    wind_from_deg: float = setting(270.0, check=_finite, parse=parse_float, example=90.0, metavar="DEG",
                                   help="where the wind comes from, degrees clockwise from north (default 270: west)")
    sensor_noise: str = setting("none", check=_choice(*SENSOR_NOISE), example="rtk",
                                help="noise on the state the controller sees: none or rtk (RTK-GNSS-like)")
    map_cell_m: float | None = setting(0.01, check=_optional_positive, parse=parse_float, example=0.02,
                                       help="cell of the fused map in metres (default 0.01)")
    telemetry_rate_hz: float = setting(20.0, check=_positive, parse=parse_float, example=10.0,
                                       help="telemetry sampling rate (default 20 Hz)")
    cache_dir: Path | None = setting(None, check=_optional_path, parse=Path, example="cache",
                                     help="cache of fields, textures and initialisations (default $UAVSIM_CACHE "
                                          "or ~/.cache/uavsim)")
    eval_region_m: tuple[float, float, float, float] | None = setting(
        None, check=_region, parse=parse_region, example=(0.0, 0.0, 10.0, 8.0), metavar="X0,Y0,X1,Y1",
        help="also report the map's mIoU inside this rectangle (metres), e.g. a part held out from training")
    objective: str = setting("miou", check=_choice(*OBJECTIVES), example="weed",
                             help="what the mission maximises: miou (field mIoU, the default), interest (crop/weed "
                                  "mIoU) or weed (weed IoU); rules, prices, the oracle and the summaries use it")
    fusion: str = setting("finest", check=_choice(*FUSIONS), example="bayes",
                          help="how the map fuses images: finest (the finest-GSD label of each cell, the paper's) or "
                               "bayes (a class posterior per cell, each image weighed by its GSD's confusion on the "
                               "init field)")
    price_scale: float = setting(1.0, check=_non_negative, parse=parse_float, example=0.5,
                                 help="scale of the price of time (default 1: the slope of the init field's lawnmower "
                                      "curve); lower values descend more")
    strategy_options: tuple[tuple[str, Any], ...] = setting(
        (), check=_options, parse=parse_options, example={"min_gain": 0.002}, metavar="KEY=VALUE,...",
        help="settings of the strategy's rule beyond its registration, e.g. ucb_beta=2 (checked against the rule)")
    precision: str = setting("auto", check=_choice(*PRECISIONS), example="fp32",
                             help="network precision: auto (the faster of fp32 and bf16 with the same labels, "
                                  "measured once per machine and cached; $UAVSIM_PRECISION sets it where this "
                                  "flag is auto), fp32 or bf16")
    context_pass: str = setting("weights", check=_choice(*CONTEXT_PASSES), example="off",
                                help="the network's context pass (images finer than a coarser GSD also segmented "
                                     "shrunk to it, the two averaged): weights (as the weights' metadata records; "
                                     "the shipped CIR weights run one below 2.5 cm/px, the RGB weights none) or off")
    device: str = setting("auto", check=_choice(*DEVICES), example="cpu",
                          help="where the network runs: auto (a CUDA GPU where torch sees one, else the CPU), "
                               "cpu or cuda (an error without a GPU)")
    sweep_direction: str | float = setting(
        0.0, check=_sweep, parse=parse_sweep, example="auto", metavar="auto|DEG",
        help="direction of the coverage lanes and the image yaw, degrees counter-clockwise from east (default 0: "
             "north-up images, lanes east-west), or auto: the direction in which the field's data is narrowest "
             "(fewest lanes); descents fly at their parent's yaw")

    def __post_init__(self) -> None:
        for name, spec in settings().items():
            try:
                value = spec.check(getattr(self, name))
            except ValueError as exc:
                raise ConfigError(name, str(exc)) from None
            object.__setattr__(self, name, value)
        self._check_together()

    def _check_together(self) -> None:
        """What one field alone cannot say."""
        if self.lawnmower_gsd_cm is not None and self.strategy != "lawnmower":
            raise ConfigError("lawnmower_gsd_cm", "applies to --strategy lawnmower only "
                                                  "(adaptive strategies start at the coarsest level)")
        try:
            self.levels  # noqa: B018 - the altitudes of the levels, computed once
        except ValueError as exc:
            raise ConfigError("gsd_levels_cm", str(exc)) from None
        if self.adaptive and len(self.levels) < 2:
            raise ConfigError("gsd_levels_cm", f"strategy {self.strategy!r} needs at least two levels, "
                                               f"got {self.levels.gsd_cm}")
        if self.lawnmower_gsd_cm is not None:
            try:
                altitude_levels(self.camera_model, [self.lawnmower_gsd_cm])
            except ValueError as exc:
                raise ConfigError("lawnmower_gsd_cm", str(exc)) from None
        if self.strategy_options:
            from planner.registry import make

            try:
                make(self.strategy, **dict(self.strategy_options))
            except (TypeError, ValueError) as exc:
                raise ConfigError("strategy_options", str(exc)) from None
        try:
            self.profile  # noqa: B018 - loads and checks the vehicle profile now
        except (ValueError, FileNotFoundError) as exc:
            raise ConfigError("vehicle", str(exc).removeprefix("--vehicle: ")) from None

    # ------------------------------------------------------------------ derived, computed once
    @cached_property
    def camera_model(self) -> CameraModel:
        return self.camera if isinstance(self.camera, CameraModel) else camera_profile(self.camera)

    @cached_property
    def levels(self) -> AltitudeLevels:
        """The GSD levels and the altitudes that serve them (the coarsest is h_max)."""
        return altitude_levels(self.camera_model, self.gsd_levels_cm)

    @cached_property
    def plan_altitude(self) -> float:
        """Altitude of the coverage plan: h_max, or the lawnmower's own GSD."""
        if self.adaptive or self.lawnmower_gsd_cm is None:
            return self.levels.h_max
        return altitude_levels(self.camera_model, [self.lawnmower_gsd_cm]).h_max

    @cached_property
    def profile(self) -> VehicleProfile:
        """The vehicle and its trajectory limits."""
        return load_profile(self.vehicle)

    @property
    def limits(self) -> TrajectoryLimits:
        return self.profile.limits

    def wind(self) -> WindParams | None:
        """The flight's wind (seeded by seed), None when calm."""
        if self.wind_mps == 0:
            return None
        return WindParams(mean_speed_mps=self.wind_mps, direction_deg=self.wind_from_deg, seed=self.seed)

    def noise(self) -> SensorNoise | None:
        """The controller's sensor noise (seeded by seed), None for none."""
        return SensorNoise.rtk(seed=self.seed + 1) if self.sensor_noise == "rtk" else None

    def sweep_direction_deg(self, field: Field) -> float:
        """The coverage plan's direction over `field` (degrees from east): the setting, or with
        'auto' the field's own narrowest direction (planner.coverage.sweep_direction_deg)."""
        if self.sweep_direction == "auto":
            from planner.coverage import sweep_direction_deg

            return sweep_direction_deg(field.data_mask)
        return float(self.sweep_direction)

    @property
    def field_spec(self) -> str:
        return self.field if self.field is not None else f"synthetic:{self.seed}"

    @property
    def adaptive(self) -> bool:
        """Whether the strategy makes decisions (everything but the lawnmower)."""
        return self.strategy != "lawnmower"

    def replace(self, **changes: Any) -> "MissionConfig":
        """A copy with some settings changed, checked again (dataclasses.replace)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Every setting as a plain JSON value (what results.json records)."""
        out: dict[str, Any] = {}
        for name in settings():
            v = getattr(self, name)
            if isinstance(v, Path):
                v = str(v)
            elif isinstance(v, CameraModel):
                v = dataclasses.asdict(v)
            elif name == "strategy_options":
                v = dict(v)
            elif isinstance(v, tuple):
                v = list(v)
            out[name] = v
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "MissionConfig":
        """The config that to_dict() wrote (unknown keys are an error naming them)."""
        unknown = set(data) - set(settings())
        if unknown:
            raise ValueError(f"unknown mission settings {sorted(unknown)}")
        values = dict(data)
        if isinstance(values.get("camera"), Mapping):
            values["camera"] = CameraModel(**values["camera"])
        for name in ("gsd_levels_cm", "eval_region_m"):
            if isinstance(values.get(name), list):
                values[name] = tuple(values[name])
        return cls(**values)

    # ------------------------------------------------------------------ checks that need a field
    def check_field(self, field: Field, role: str, altitude_m: float) -> None:
        """As soon as a field is loaded: it has data to map, and its coverage plan at altitude_m
        stays within MAX_PLAN_WAYPOINTS (counted from the field's extent and the footprint,
        before any plan is built). role names the option ("--field", "--init-field")."""
        from sim.flight.simulator import CAPTURE_TOLERANCE_M  # loads PyBullet: only once a field is loaded

        box = field.data_mask.bounds
        if box is None:
            raise ValueError(f"{role} {field.name}: the field has no data to map (every label is 255, no-data)")
        fw, fh = self.camera_model.footprint(altitude_m)
        spacing = (fw - 2.0 * CAPTURE_TOLERANCE_M, fh - 2.0 * CAPTURE_TOLERANCE_M)
        if min(spacing) <= 0:
            return  # the planner refuses such a footprint with its own message
        count = grid_counts(box.width, spacing[0]) * grid_counts(box.height, spacing[1])
        if count > MAX_PLAN_WAYPOINTS:
            gsd_cm = 100.0 * self.camera_model.gsd(altitude_m)
            raise ValueError(
                f"{role} {field.name}: covering its {box.width:g} m x {box.height:g} m at {gsd_cm:g} cm/px "
                f"({altitude_m:.2f} m) takes {count:,} waypoints, above the limit of {MAX_PLAN_WAYPOINTS:,} per plan; "
                "use a smaller field or coarser GSD levels")

    def check_resolvable(self, field: Field, role: str) -> None:
        """Refuse a GSD finer than the field's own: its images would be upsampled texture, detail
        that is not there, scored as if it were."""
        finest = min(self.levels.gsd_cm) if self.adaptive else 100.0 * self.camera_model.gsd(self.plan_altitude)
        if finest < 100.0 * field.gsd_m * (1.0 - 1e-9):
            name = "lawnmower_gsd_cm" if not self.adaptive and self.lawnmower_gsd_cm is not None else "gsd_levels_cm"
            raise ValueError(f"{flag_of(name)}: {finest:g} cm/px is finer than {role} {field.name}'s own "
                             f"{100 * field.gsd_m:g} cm/px (it would render upsampled texture); use levels of at "
                             "least the field's GSD")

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
