"""Protocols: which missions an experiment flies, as (test field, init field) pairs x strategies x
seeds x vehicles, with the GSD levels and a fixed compute time.

A user's protocol is a small JSON or TOML file with these keys (only `pairs` is required):

    name            str    the protocol's name (default: the file's stem)
    pairs           list   [{"test": FIELD, "init": FIELD}, ...]; FIELD is a field spec (a folder,
                           synthetic:SEED[:WxH][:PRESET]) or the name of a reference field
                           (e.g. "weedmap-003", looked up in $UAVSIM_FIELDS or ../shared/fields)
    strategies      list   strategy names (sim.run --strategy); "lawnmower" flies once per
                           lawnmower GSD (default: every strategy)
    lawnmower_gsd_cm list  the lawnmower's GSDs (default: every level)
    levels_cm       list   GSD levels of the adaptive strategies, cm/px (default 1.0 .. 3.0)
    seeds           list   integer seeds (default [0, 1, 2]); a seed sets the GP optimiser's and
                           the flight's random draws (gusts, sensor noise) where they are on
    compute_time_s  float  fixed compute time per image and decision (default 0.1): results must
                           not depend on how many runs share the machine
    vehicles        list   vehicle profile names or files (sim.run --vehicle; default ["quadrotor"])
    wind_mps        float  W20 mean wind with Dryden gusts, seeded per run (default 0: calm)
    sensor_noise    str    none | rtk: noise on the state the controller sees (default none)
    renderer        str    auto | egl | tiny (default auto)
    options         dict   per strategy name, extra sim.run options, e.g.
                           {"adaptive": {"price_scale": 0.5}}

Each run has its own folder under the experiment's output: <test field>/<vehicle>/<run name>/seed<N>.
"""
from __future__ import annotations

import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from planner.altitudes import DEFAULT_GSD_LEVELS_CM
from planner.strategies import STRATEGY_NAMES
from sim.world.field_io import resolve_field_ref

DEFAULT_SEEDS = (0, 1, 2)
DEFAULT_COMPUTE_TIME_S = 0.1
DEFAULT_VEHICLES = ("quadrotor",)
KNOWN_KEYS = {"name", "pairs", "strategies", "lawnmower_gsd_cm", "levels_cm", "seeds", "compute_time_s", "vehicles",
              "renderer", "options", "wind_mps", "sensor_noise"}
OPTION_KEYS = {"price_scale"}


@dataclass(frozen=True)
class RunSpec:
    """One mission of a protocol."""

    name: str  # "lawnmower-1.5", "adaptive", ...
    strategy: str
    gsd_cm: float | None  # the lawnmower's GSD; None for the adaptive strategies
    test_field: str
    init_field: str
    seed: int
    levels_cm: tuple[float, ...]
    compute_time_s: float
    vehicle: str
    renderer: str = "auto"
    options: tuple[tuple[str, Any], ...] = ()
    wind_mps: float = 0.0
    sensor_noise: str = "none"

    @property
    def run_dir(self) -> str:
        """Folder of the run, relative to the experiment's output folder."""
        return f"{field_label(self.test_field)}/{self.vehicle}/{self.name}/seed{self.seed}"

    def key(self) -> dict:
        """What identifies the run in runs.jsonl."""
        return {"strategy": self.name, "gsd": self.gsd_cm, "test_field": field_label(self.test_field),
                "init_field": field_label(self.init_field), "seed": self.seed, "vehicle": self.vehicle}


@dataclass(frozen=True)
class Protocol:
    name: str
    pairs: tuple[tuple[str, str], ...]
    strategies: tuple[str, ...] = STRATEGY_NAMES
    lawnmower_gsd_cm: tuple[float, ...] | None = None
    levels_cm: tuple[float, ...] = DEFAULT_GSD_LEVELS_CM
    seeds: tuple[int, ...] = DEFAULT_SEEDS
    compute_time_s: float = DEFAULT_COMPUTE_TIME_S
    vehicles: tuple[str, ...] = DEFAULT_VEHICLES
    renderer: str = "auto"
    options: dict = field(default_factory=dict)
    wind_mps: float = 0.0
    sensor_noise: str = "none"

    @property
    def lawnmower_is_deterministic(self) -> bool:
        """Calm air and exact state: a lawnmower's seed changes nothing (it has no decision rule)."""
        return self.wind_mps == 0 and self.sensor_noise == "none"

    def runs(self) -> list[RunSpec]:
        """Every mission: per vehicle, pair and seed, the lawnmower at each GSD, then the other
        strategies. A deterministic lawnmower flies with the first seed only."""
        out = []
        lm_gsds = self.lawnmower_gsd_cm if self.lawnmower_gsd_cm is not None else self.levels_cm
        for vehicle in self.vehicles:
            for test, init in self.pairs:
                for seed in self.seeds:
                    for strategy in self.strategies:
                        if strategy == "lawnmower" and seed != self.seeds[0] and self.lawnmower_is_deterministic:
                            continue
                        opts = tuple(sorted(self.options.get(strategy, {}).items()))
                        common = dict(test_field=test, init_field=init, seed=seed, levels_cm=self.levels_cm,
                                      compute_time_s=self.compute_time_s, vehicle=vehicle, renderer=self.renderer,
                                      options=opts, wind_mps=self.wind_mps, sensor_noise=self.sensor_noise)
                        if strategy == "lawnmower":
                            out += [RunSpec(f"lawnmower-{g:g}", "lawnmower", g, **common) for g in sorted(lm_gsds)]
                        else:
                            out.append(RunSpec(strategy, strategy, None, **common))
        return out


def field_label(spec: str) -> str:
    """A short, folder-safe name of a field spec (reference fields by their name)."""
    path = Path(spec)
    label = path.name if ("/" in spec or path.is_dir()) else spec
    return re.sub(r"[^A-Za-z0-9._-]+", "_", label).strip("_") or "field"


def _floats(value: Any, key: str, where: str) -> tuple[float, ...]:
    if not isinstance(value, list) or not value:
        raise ValueError(f"{where}: {key} must be a non-empty list of numbers, got {value!r}")
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ValueError(f"{where}: {key} must hold numbers > 0, got {v!r}")
        out.append(float(v))
    return tuple(out)


def _strings(value: Any, key: str, where: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
        raise ValueError(f"{where}: {key} must be a non-empty list of names, got {value!r}")
    return tuple(value)


def check_seeds(seeds: Any, what: str) -> tuple[int, ...]:
    """A non-empty list of integer seeds 0 .. 2**32 - 1 (what numpy and scikit-learn accept)."""
    if not isinstance(seeds, (list, tuple)) or not seeds or not all(isinstance(s, int) and not isinstance(s, bool)
                                                                    and 0 <= s < 2**32 for s in seeds):
        raise ValueError(f"{what} must be a non-empty list of integers 0 .. 2**32 - 1, got {seeds!r}")
    return tuple(seeds)


def protocol_from_dict(data: dict, where: str, default_name: str = "protocol") -> Protocol:
    """Check a protocol's keys and values; errors name the file (`where`) and the key."""
    if not isinstance(data, dict):
        raise ValueError(f"{where}: a protocol must be an object/table, got {type(data).__name__}")
    unknown = set(data) - KNOWN_KEYS
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)}; known keys: {', '.join(sorted(KNOWN_KEYS))}")
    pairs = data.get("pairs")
    if not isinstance(pairs, list) or not pairs:
        raise ValueError(f"{where}: pairs must be a non-empty list of {{\"test\": FIELD, \"init\": FIELD}}, got {pairs!r}")
    parsed_pairs = []
    for p in pairs:
        if not (isinstance(p, dict) and set(p) == {"test", "init"} and all(isinstance(p[k], str) and p[k] for k in p)):
            raise ValueError(f"{where}: each pair must be {{\"test\": FIELD, \"init\": FIELD}}, got {p!r}")
        parsed_pairs.append((resolve_field_ref(p["test"]), resolve_field_ref(p["init"])))
    kw: dict[str, Any] = {}
    if "strategies" in data:
        kw["strategies"] = _strings(data["strategies"], "strategies", where)
        bad = [s for s in kw["strategies"] if s not in STRATEGY_NAMES]
        if bad:
            raise ValueError(f"{where}: unknown strategies {bad}; known: {', '.join(STRATEGY_NAMES)}")
    for key in ("lawnmower_gsd_cm", "levels_cm"):
        if key in data:
            kw[key] = _floats(data[key], key, where)
    if "seeds" in data:
        kw["seeds"] = check_seeds(data["seeds"], f"{where}: seeds")
    if "compute_time_s" in data:
        ct = data["compute_time_s"]
        if isinstance(ct, bool) or not isinstance(ct, (int, float)) or not (math.isfinite(ct) and ct >= 0):
            raise ValueError(f"{where}: compute_time_s must be a fixed number of seconds >= 0, got {ct!r}")
        kw["compute_time_s"] = float(ct)
    if "vehicles" in data:
        kw["vehicles"] = _strings(data["vehicles"], "vehicles", where)
    if "renderer" in data:
        if data["renderer"] not in ("auto", "egl", "tiny"):
            raise ValueError(f"{where}: renderer must be auto, egl or tiny, got {data['renderer']!r}")
        kw["renderer"] = data["renderer"]
    if "wind_mps" in data:
        w = data["wind_mps"]
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not (math.isfinite(w) and w >= 0):
            raise ValueError(f"{where}: wind_mps must be a number >= 0 (m/s), got {w!r}")
        kw["wind_mps"] = float(w)
    if "sensor_noise" in data:
        if data["sensor_noise"] not in ("none", "rtk"):
            raise ValueError(f"{where}: sensor_noise must be none or rtk, got {data['sensor_noise']!r}")
        kw["sensor_noise"] = data["sensor_noise"]
    if "options" in data:
        opts = data["options"]
        if not isinstance(opts, dict) or not all(isinstance(v, dict) for v in opts.values()):
            raise ValueError(f"{where}: options must map strategy names to option tables, got {opts!r}")
        for strategy, table in opts.items():
            bad = set(table) - OPTION_KEYS
            if bad:
                raise ValueError(f"{where}: options.{strategy}: unknown options {sorted(bad)}; known: {sorted(OPTION_KEYS)}")
        kw["options"] = {k: dict(v) for k, v in opts.items()}
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise ValueError(f"{where}: name must be a non-empty string, got {name!r}")
    return Protocol(name=name, pairs=tuple(parsed_pairs), **kw)


def load_protocol(path: str | Path) -> Protocol:
    """A protocol from a .json or .toml file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"protocol file {path} not found")
    try:
        text = path.read_text()
        data = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"protocol file {path}: not valid {path.suffix.lstrip('.').upper() or 'JSON'} ({exc})") from exc
    return protocol_from_dict(data, str(path), path.stem)


ALL_LAWNMOWERS_CM = [1.0, 1.5, 2.0, 2.5, 3.0]
WEEDMAP_PAIRS = [{"test": "weedmap-003", "init": "weedmap-c"}, {"test": "weedmap-c", "init": "weedmap-003"}]
DEFAULT_PAIRS = [{"test": "synthetic:0", "init": "synthetic:1"}]


def builtin_protocols() -> dict[str, Protocol]:
    """The paper's experiment on WeedMap (also under the m210 and paper-kinematics vehicles) and on
    the embedded default field, each also with h_max at 2 cm/px ("-h2": levels 1.0-2.0, compared with the same five lawnmowers), where the lawnmower
    curve is flat enough below h_max for a descent to pay (python -m sim.experiments.oracle)."""
    specs = {
        "weedmap": {"pairs": WEEDMAP_PAIRS},
        "weedmap-h2": {"pairs": WEEDMAP_PAIRS, "levels_cm": [1.0, 1.5, 2.0], "lawnmower_gsd_cm": ALL_LAWNMOWERS_CM},
        # the paper's experiment under the two other vehicle profiles; the rules are deterministic
        # in calm air with exact state, so one seed
        "weedmap-vehicles": {"pairs": WEEDMAP_PAIRS, "vehicles": ["m210", "paper-kinematics"], "seeds": [0]},
        "default": {"pairs": DEFAULT_PAIRS},
        "default-h2": {"pairs": DEFAULT_PAIRS, "levels_cm": [1.0, 1.5, 2.0], "lawnmower_gsd_cm": ALL_LAWNMOWERS_CM},
    }
    return {name: protocol_from_dict({"name": name, **spec}, f"built-in protocol {name}") for name, spec in specs.items()}


def get_protocol(name_or_path: str) -> Protocol:
    """A built-in protocol by name, or a protocol file."""
    builtins = builtin_protocols()
    if name_or_path in builtins:
        return builtins[name_or_path]
    if Path(name_or_path).suffix.lower() in (".json", ".toml"):
        return load_protocol(name_or_path)
    raise ValueError(f"--protocol: {name_or_path!r} is neither a built-in protocol ({', '.join(builtins)}) "
                     "nor a .json / .toml protocol file")


def select(runs: Iterable[RunSpec], only: set[str]) -> list[RunSpec]:
    """The runs whose name is in `only` (all when empty)."""
    return [r for r in runs if not only or r.name in only]
