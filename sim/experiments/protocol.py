"""Protocols: which missions an experiment flies. A protocol's run is a MissionConfig: the
protocol's fixed settings with the run's own on top (dataclasses.replace), so every setting a
mission has can be fixed or swept.

A protocol is a small JSON or TOML file with these keys (only `pairs` is required):

    name              str    the protocol's name (default: the file's stem)
    pairs             list   [{"test": FIELD, "init": FIELD}, ...]; FIELD is a field spec (a folder,
                             synthetic:SEED[:WxH][:PRESET]) or the name of a reference field
                             (e.g. "weedmap-003", looked up in $UAVSIM_FIELDS or ../shared/fields)
    strategies        list   strategy names (planner.strategies); "lawnmower" flies once per
                             lawnmower GSD (default: every registered strategy)
    lawnmower_gsd_cm  list   the lawnmower's GSDs (default: every level)
    seeds             list   integer seeds (default [0, 1, 2]); a seed sets the GP optimiser's and
                             the flight's random draws (gusts, sensor noise) where they are on
    vehicles          list   vehicle profile names or files (default ["quadrotor"])
    grid              table  further sweep axes: a MissionConfig setting and its values, e.g.
                             {"camera": ["weedmap-tile", "rededge-m"]}; every combination is flown
    options           table  per strategy name, settings of its runs only, e.g.
                             {"adaptive": {"price_scale": 0.5}}
    SETTING           value  any other MissionConfig setting (sim.mission.config), fixed for every run,
                             e.g. "gsd_levels_cm": [1, 1.5, 2], "wind_mps": 4, "weights": "my.pt";
                             compute_time_s defaults to 0.1 s (results must not depend on how many
                             runs share the machine)

Every run is built and checked when the protocol loads, with the checks sim.run uses, before any
mission flies; an error names the protocol file and the key. Each run has its own folder under
the experiment's output: <test field>/<vehicle>/<run name>/seed<N> (with the grid values after
the run name when there is a grid).
"""
from __future__ import annotations

import dataclasses
import difflib
import itertools
import json
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from planner.registry import registered
from sim.mission.config import ConfigError, MissionConfig, settings
from sim.world.field_io import check_field_spec, resolve_field_ref

DEFAULT_SEEDS = (0, 1, 2)
DEFAULT_COMPUTE_TIME_S = 0.1
DEFAULT_VEHICLES = ("quadrotor",)
AXES = {"pairs", "strategies", "lawnmower_gsd_cm", "seeds", "vehicles", "grid", "options"}
"""The protocol's own keys; every other key but `name` is a MissionConfig setting."""
PER_RUN = {"strategy": "strategies", "field": "pairs", "init_field": "pairs", "seed": "seeds", "vehicle": "vehicles",
           "lawnmower_gsd_cm": "lawnmower_gsd_cm"}
"""Settings each run gets from a protocol axis, never from a fixed key."""


@dataclass(frozen=True)
class RunSpec:
    """One mission of a protocol: its name and its whole configuration."""

    name: str  # "lawnmower-1.5", "adaptive", ...
    config: MissionConfig
    grid: tuple[tuple[str, Any], ...] = ()  # the grid values of this run
    field_label: str = ""  # the test field's name in folders and tables, unique in its protocol
    init_label: str = ""  # the init field's

    @property
    def strategy(self) -> str:
        return self.config.strategy

    @property
    def run_dir(self) -> str:
        """Folder of the run, relative to the experiment's output folder: unique for everything
        that tells two runs of a protocol apart (test and init field, vehicle, run, grid, seed)."""
        cfg = self.config
        point = "".join(f"_{k}-{_label(v)}" for k, v in self.grid)
        return (f"{self.field_label or field_label(cfg.field_spec)}/{_label(cfg.vehicle)}/"
                f"init-{self.init_label or field_label(cfg.init_field)}/{self.name}{point}/seed{cfg.seed}")

    def key(self) -> dict:
        """What identifies the run in runs.jsonl (sim.experiments.rows.RunRow's first fields)."""
        cfg = self.config
        return {"run": self.name, "strategy": cfg.strategy, "gsd": cfg.lawnmower_gsd_cm,
                "test_field": self.field_label or field_label(cfg.field_spec),
                "init_field": self.init_label or field_label(cfg.init_field), "seed": cfg.seed,
                "vehicle": cfg.vehicle, "grid": {k: _plain(v) for k, v in self.grid}}


@dataclass(frozen=True)
class Protocol:
    name: str
    pairs: tuple[tuple[str, str], ...]
    base: MissionConfig = field(default_factory=lambda: MissionConfig(compute_time_s=DEFAULT_COMPUTE_TIME_S))
    strategies: tuple[str, ...] = ()  # () : every registered strategy
    lawnmower_gsd_cm: tuple[float, ...] | None = None
    seeds: tuple[int, ...] = DEFAULT_SEEDS
    vehicles: tuple[str, ...] = DEFAULT_VEHICLES
    grid: tuple[tuple[str, tuple], ...] = ()
    options: dict = field(default_factory=dict)

    @property
    def compute_time_s(self) -> float | None:
        return self.base.compute_time_s

    @property
    def lawnmower_is_deterministic(self) -> bool:
        """Calm air and exact state: a lawnmower's seed changes nothing (it has no decision rule)."""
        return self.base.wind_mps == 0 and self.base.sensor_noise == "none"

    def runs(self) -> list[RunSpec]:
        """Every mission: per vehicle, pair, grid point and seed, the lawnmower at each GSD, then
        the other strategies. A deterministic lawnmower flies with the first seed only."""
        out = []
        strategies = self.strategies or registered()
        lm_gsds = self.lawnmower_gsd_cm if self.lawnmower_gsd_cm is not None else self.base.gsd_levels_cm
        names = [k for k, _ in self.grid]
        labels = unique_labels([spec for pair in self.pairs for spec in pair])
        for vehicle in self.vehicles:
            for test, init in self.pairs:
                for values in itertools.product(*(v for _, v in self.grid)):
                    point = dict(zip(names, values))
                    for seed in self.seeds:
                        for strategy in strategies:
                            if strategy == "lawnmower" and seed != self.seeds[0] and self.lawnmower_is_deterministic:
                                continue
                            common = dict(field=test, init_field=init, seed=seed, vehicle=vehicle, strategy=strategy,
                                          **point, **self.options.get(strategy, {}))
                            grid = tuple(point.items())
                            tags = dict(field_label=labels[test], init_label=labels[init])
                            if strategy == "lawnmower":
                                out += [RunSpec(f"lawnmower-{g:g}", self.base.replace(**common, lawnmower_gsd_cm=g), grid,
                                                **tags) for g in sorted(lm_gsds)]
                            else:
                                out.append(RunSpec(strategy, self.base.replace(**common), grid, **tags))
        return out


def unique_labels(specs: Iterable[str]) -> dict[str, str]:
    """A folder-safe label per distinct field spec, unique among them: the field's name, and a
    short digest of the spec where two specs share a name (a/good and b/good)."""
    import hashlib

    distinct = list(dict.fromkeys(specs))
    names = {spec: field_label(spec) for spec in distinct}
    clash = {n for n in names.values() if list(names.values()).count(n) > 1}
    return {spec: (f"{name}-{hashlib.sha256(str(Path(spec).resolve()).encode()).hexdigest()[:6]}" if name in clash else name)
            for spec, name in names.items()}


def field_label(spec: str) -> str:
    """A short, folder-safe name of a field spec (reference fields by their name)."""
    path = Path(spec)
    label = path.name if ("/" in spec or path.is_dir()) else spec
    return _label(label) or "field"


def _label(value: Any) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", str(_plain(value))).strip("_")


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return list(value)
    if isinstance(value, Path):
        return str(value)
    return value


def _floats(value: Any, key: str, where: str) -> tuple[float, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                           for v in value):
        raise ValueError(f"{where}: {key} must be a non-empty list of numbers, got {value!r}")
    return tuple(float(v) for v in value)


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


def parse_seeds(text: str, option: str = "--seeds") -> tuple[int, ...]:
    """Comma-separated seeds from the command line, checked as a protocol's are."""
    try:
        seeds = [int(s) for s in text.split(",")]
    except ValueError:
        raise ValueError(f"{option}: expected comma-separated integers, got {text!r}") from None
    return check_seeds(seeds, option)


def _setting_value(name: str, value: Any) -> Any:
    """A setting's value as JSON/TOML gives it (lists for tuples)."""
    if isinstance(value, list) and name in ("gsd_levels_cm", "eval_region_m"):
        return tuple(value)
    return value


def _unknown_key(key: str, where: str, known: Iterable[str]) -> ValueError:
    close = difflib.get_close_matches(key, list(known), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return ValueError(f"{where}: unknown key {key!r}{hint} (a protocol's keys: name, {', '.join(sorted(AXES))}, "
                      "and any mission setting of sim.mission.config)")


def protocol_from_dict(data: dict, where: str, default_name: str = "protocol") -> Protocol:
    """Check a protocol and every run it makes; errors name the file (`where`) and the key."""
    if not isinstance(data, dict):
        raise ValueError(f"{where}: a protocol must be an object/table, got {type(data).__name__}")
    table = settings()
    fixed: dict[str, Any] = {"compute_time_s": DEFAULT_COMPUTE_TIME_S}
    for key, value in data.items():
        if key == "name" or key in AXES:
            continue
        if key in PER_RUN:
            raise ValueError(f"{where}: {key} is set per run by the protocol's {PER_RUN[key]!r}, not as a fixed key")
        if key not in table:
            raise _unknown_key(key, where, [*AXES, *table])
        fixed[key] = _setting_value(key, value)
    ct = fixed["compute_time_s"]
    if isinstance(ct, bool) or not isinstance(ct, (int, float)):
        raise ValueError(f"{where}: compute_time_s must be a fixed number of seconds >= 0 (results must not depend on "
                         f"how many runs share the machine), got {ct!r}")
    try:
        base = MissionConfig(**fixed)
    except ConfigError as exc:
        raise ValueError(f"{where}: {exc.field}: {exc.detail}") from None

    pairs = data.get("pairs")
    if not isinstance(pairs, list) or not pairs:
        raise ValueError(f"{where}: pairs must be a non-empty list of {{\"test\": FIELD, \"init\": FIELD}}, got {pairs!r}")
    parsed_pairs = []
    for i, p in enumerate(pairs):
        if not (isinstance(p, dict) and set(p) == {"test", "init"} and all(isinstance(p[k], str) and p[k] for k in p)):
            raise ValueError(f"{where}: each pair must be {{\"test\": FIELD, \"init\": FIELD}}, got {p!r}")
        specs = (resolve_field_ref(p["test"]), resolve_field_ref(p["init"]))
        for role, spec in zip(("test", "init"), specs):
            try:
                check_field_spec(spec)
            except (ValueError, FileNotFoundError) as exc:
                raise ValueError(f"{where}: pairs[{i}].{role}: {exc}") from None
        parsed_pairs.append(specs)
    kw: dict[str, Any] = {}
    if "strategies" in data:
        kw["strategies"] = _strings(data["strategies"], "strategies", where)
    if "lawnmower_gsd_cm" in data:
        kw["lawnmower_gsd_cm"] = _floats(data["lawnmower_gsd_cm"], "lawnmower_gsd_cm", where)
    if "seeds" in data:
        kw["seeds"] = check_seeds(data["seeds"], f"{where}: seeds")
    if "vehicles" in data:
        kw["vehicles"] = _strings(data["vehicles"], "vehicles", where)
    if "grid" in data:
        grid = data["grid"]
        if not isinstance(grid, dict) or not all(isinstance(v, list) and v for v in grid.values()):
            raise ValueError(f"{where}: grid must map mission settings to non-empty lists of values, got {grid!r}")
        for key in grid:
            if key in PER_RUN or key not in table:
                raise ValueError(f"{where}: grid.{key}: not a setting a grid can sweep "
                                 f"({'set per run by ' + repr(PER_RUN[key]) if key in PER_RUN else 'unknown'})")
        kw["grid"] = tuple((k, tuple(_setting_value(k, v) for v in vs)) for k, vs in grid.items())
    if "options" in data:
        opts = data["options"]
        if not isinstance(opts, dict) or not all(isinstance(v, dict) for v in opts.values()):
            raise ValueError(f"{where}: options must map strategy names to setting tables, got {opts!r}")
        for strategy, table_ in opts.items():
            for key in table_:
                if key in PER_RUN or key not in table:
                    raise ValueError(f"{where}: options.{strategy}.{key}: not a setting a strategy's runs can set")
        kw["options"] = {k: {kk: _setting_value(kk, vv) for kk, vv in v.items()} for k, v in opts.items()}
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise ValueError(f"{where}: name must be a non-empty string, got {name!r}")
    protocol = Protocol(name=name, pairs=tuple(parsed_pairs), base=base, **kw)
    check_runs(protocol, where)
    return protocol


def check_runs(protocol: Protocol, where: str) -> None:
    """Build every run's configuration (each checked as sim.run checks one) and refuse strategies
    of `options` that fly no run; an error names the protocol key that set the bad value."""
    known = registered()
    for strategy in protocol.strategies:
        if strategy not in known:
            close = difflib.get_close_matches(strategy, known, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ValueError(f"{where}: strategies: unknown strategy {strategy!r}{hint} (registered: {', '.join(known)})")
    for key in ("strategies", "seeds", "vehicles", "lawnmower_gsd_cm"):
        values = list(getattr(protocol, key) or ())
        repeated = sorted({str(v) for v in values if values.count(v) > 1})
        if repeated:
            raise ValueError(f"{where}: {key}: {', '.join(repeated)} given more than once (each run is flown once)")
    pairs = [tuple(str(Path(s).resolve()) if "/" in s else s for s in pair) for pair in protocol.pairs]
    twice = sorted({f"{t} with {i}" for t, i in pairs if pairs.count((t, i)) > 1})
    if twice:
        raise ValueError(f"{where}: pairs: {', '.join(twice)} given more than once (each run is flown once)")
    flown = set(protocol.strategies or known)
    for strategy in protocol.options:
        if strategy not in flown:
            close = difflib.get_close_matches(strategy, sorted(flown), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ValueError(f"{where}: options.{strategy}: no run of the protocol has this strategy{hint}")
    try:
        protocol.runs()
    except ConfigError as exc:
        source = PER_RUN.get(exc.field)
        if source is None:
            keyed = [k for k, _ in protocol.grid if k == exc.field]
            source = f"grid.{exc.field}" if keyed else f"options (setting {exc.field})"
        raise ValueError(f"{where}: {source}: {exc.detail}") from None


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


def builtin_specs() -> dict[str, dict]:
    """The paper's experiment on WeedMap (also under the m210 and paper-kinematics vehicles, scored on
    weed IoU, and with the RedEdge-M's full sensor) and on
    the embedded default field, each also with h_max at 2 cm/px ("-h2": levels 1.0-2.0, compared with
    the same five lawnmowers), where the lawnmower curve is flat enough below h_max for a descent to
    pay (python -m sim oracle)."""
    return {
        "weedmap": {"pairs": WEEDMAP_PAIRS},
        "weedmap-h2": {"pairs": WEEDMAP_PAIRS, "gsd_levels_cm": [1.0, 1.5, 2.0], "lawnmower_gsd_cm": ALL_LAWNMOWERS_CM},
        # the paper's experiment under the two other vehicle profiles; the rules are deterministic
        # in calm air with exact state, so one seed
        "weedmap-vehicles": {"pairs": WEEDMAP_PAIRS, "vehicles": ["m210", "paper-kinematics"], "seeds": [0]},
        # the paper's experiment scored on weed IoU (what the paper says it maximises: the classes of
        # interest), and flown with the RedEdge-M's own 1280 x 960 sensor (GSD 1-3 cm/px at 14-43 m)
        "weedmap-weed": {"pairs": WEEDMAP_PAIRS, "objective": "weed", "seeds": [0]},
        "weedmap-rededge": {"pairs": WEEDMAP_PAIRS, "camera": "rededge-m", "seeds": [0]},
        "default": {"pairs": DEFAULT_PAIRS},
        "default-h2": {"pairs": DEFAULT_PAIRS, "gsd_levels_cm": [1.0, 1.5, 2.0], "lawnmower_gsd_cm": ALL_LAWNMOWERS_CM},
        "default-h2-weed": {"pairs": DEFAULT_PAIRS, "gsd_levels_cm": [1.0, 1.5, 2.0], "lawnmower_gsd_cm": ALL_LAWNMOWERS_CM,
                            "objective": "weed", "seeds": [0]},
        # a regime-map point flown (sim.experiments.regimes): a 1 ha farm field with 60 % of its
        # footprints weed-free, scored on weed IoU, the rules fitted on another seed's 1 ha field
        "farm-weed": {"pairs": [{"test": "synthetic:401:100x100:farm-w60", "init": "synthetic:901:100x100:farm-w60"}],
                      "objective": "weed", "seeds": [0],
                      "strategies": ["lawnmower", "adaptive-field", "adaptive-field-ucb", "adaptive-field-fit"]},
    }


def builtin_protocols() -> dict[str, Protocol]:
    return {name: protocol_from_dict({"name": name, **spec}, f"built-in protocol {name}")
            for name, spec in builtin_specs().items()}


def get_protocol(name_or_path: str) -> Protocol:
    """A built-in protocol by name, or a protocol file."""
    specs = builtin_specs()
    if name_or_path in specs:
        return protocol_from_dict({"name": name_or_path, **specs[name_or_path]}, f"built-in protocol {name_or_path}")
    if Path(name_or_path).suffix.lower() in (".json", ".toml"):
        return load_protocol(name_or_path)
    raise ValueError(f"--protocol: {name_or_path!r} is neither a built-in protocol ({', '.join(specs)}) "
                     "nor a .json / .toml protocol file")


def select(runs: Iterable[RunSpec], only: set[str]) -> list[RunSpec]:
    """The runs whose name is in `only` (all when empty)."""
    return [r for r in runs if not only or r.name in only]


def with_seeds(protocol: Protocol, seeds: tuple[int, ...]) -> Protocol:
    return dataclasses.replace(protocol, seeds=seeds)
