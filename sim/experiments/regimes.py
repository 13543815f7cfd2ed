"""The regime map: where does adaptation pay, and do the rules find it?

A sweep over farm fields (sim.world.farm: field-scale weed patches, a weed-free share set by the
preset) of several areas and weed-free shares, and over the mission's objective, GSD level range,
camera and vehicle. At every point it reports the oracle's best margin over the lawnmower curve
(planner.oracle: descents by true gain per second) and each rule's margin, all scored on region
tiles (planner.tile_mission), the rules fitted on an init field of the same kind (another seed)
and never on the test field. A field's tiles (every region at every level, rendered and
segmented, planner.initialisation) are computed once per (field, camera, levels) and shared by
the objectives and vehicles; fields are the unit of work, in this process or as Ray tasks.
Headline points are confirmed by flying them (sim.experiments with a protocol per point).
"""
from __future__ import annotations

import itertools
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Iterable

REGIMES_FILE = "regimes.jsonl"
REGIMES_SUMMARY = "regimes.md"
REGIMES_FIGURE = "fig_regimes.png"
RULES = ("adaptive", "adaptive-field", "adaptive-field-ucb", "adaptive-field-fit", "linear")
AREA_SIDES_M = {0.25: (50, 50), 1.0: (100, 100), 4.0: (200, 200), 9.0: (300, 300)}
LEVEL_RANGES = {"1-3": (1.0, 1.5, 2.0, 2.5, 3.0), "1-5": (1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0)}
TEST_SEED, INIT_SEED = 401, 901


@dataclass(frozen=True)
class RegimeGrid:
    """What the map sweeps (the defaults are the README's)."""

    weed_free: tuple[float, ...] = (0.3, 0.6, 0.9)
    area_ha: tuple[float, ...] = (0.25, 1.0, 4.0)
    objectives: tuple[str, ...] = ("miou", "weed")
    level_ranges: tuple[str, ...] = ("1-3", "1-5")
    cameras: tuple[str, ...] = ("weedmap-tile", "rededge-m")
    vehicles: tuple[str, ...] = ("quadrotor", "m210")
    seeds: tuple[int, ...] = (TEST_SEED,)
    init_area_ha: float = 1.0

    def fields(self) -> list["FieldJob"]:
        """The units of work: one test field at one camera and level range."""
        jobs = []
        for wf, area, levels, camera, seed in itertools.product(self.weed_free, self.area_ha, self.level_ranges,
                                                                self.cameras, self.seeds):
            jobs.append(FieldJob(farm_spec(seed, area, wf), farm_spec(INIT_SEED, self.init_area_ha, wf), wf, area,
                                 levels, camera, seed, self.objectives, self.vehicles))
        return jobs


def farm_spec(seed: int, area_ha: float, weed_free: float) -> str:
    w, h = AREA_SIDES_M.get(area_ha) or (round(math.sqrt(area_ha * 1e4)),) * 2
    return f"synthetic:{seed}:{w}x{h}:farm-w{round(100 * weed_free)}"


@dataclass(frozen=True)
class FieldJob:
    test: str
    init: str
    weed_free: float
    area_ha: float
    levels: str
    camera: str
    seed: int
    objectives: tuple[str, ...]
    vehicles: tuple[str, ...]


@dataclass
class RegimeRow:
    """One point of the map: its settings, the oracle's best margin and each rule's."""

    weed_free: float
    area_ha: float
    levels: str
    camera: str
    vehicle: str
    objective: str
    seed: int
    test: str
    init: str
    regions: int
    lawnmower: list  # [(time s, objective)] per level, by time
    oracle_margin: float
    oracle_at_s: float
    oracle_descents: int
    rules: dict = field(default_factory=dict)  # name -> {margin, time_s, score, descents}

    @property
    def best_rule(self) -> tuple[str, float]:
        name = max(self.rules, key=lambda n: self.rules[n]["margin"])
        return name, self.rules[name]["margin"]


def fly_field(job: FieldJob, cache_dir: Path | None = None, compute_time_s: float = 0.1,
              log: Callable[[str], None] = lambda m: None) -> list[RegimeRow]:
    """Every row of one field job: the tiles of the test and the init field, then per objective
    and vehicle the lawnmower curve, the oracle and the rules."""
    from perception.inference import Segmenter
    from perception.weights import weights_for_bands
    from planner.oracle import oracle_curve
    from planner.registry import make
    from planner.tile_mission import curve_at, lawnmower_tiles, tile_mission
    from sim.mission.config import MissionConfig
    from sim.mission.offline_init import initialisation_data
    from sim.mission.pricing import lawnmower_time_s, leg_duration, pricing_context
    from sim.world.field_io import resolve_field

    levels = LEVEL_RANGES[job.levels]
    base = MissionConfig(strategy="adaptive-field", field=job.test, init_field=job.init, gsd_levels_cm=levels,
                         camera=job.camera, compute_time_s=compute_time_s, cache_dir=cache_dir)
    test_field = resolve_field(job.test, cache_dir=cache_dir)
    init_field = resolve_field(job.init, cache_dir=cache_dir)
    segmenter = Segmenter(weights_for_bands(test_field.bands))
    log(f"regimes: tiles of {job.test} ({job.camera}, {job.levels} cm/px)")
    test_data, _ = initialisation_data(test_field, base.levels, segmenter, base.renderer, cache_dir)
    init_data, _ = initialisation_data(init_field, base.levels, segmenter, base.renderer, cache_dir)
    rows = []
    for vehicle in job.vehicles:
        config = base.replace(vehicle=vehicle)
        leg = leg_duration(config.limits)
        camera, compute = config.camera_model, compute_time_s
        lm_times = [lawnmower_time_s(camera, test_field, h, leg, compute) for h in config.levels.altitudes_m]
        test_context = pricing_context(config, test_field, len(test_data.regions), chain=False)
        init_context = pricing_context(config, init_field, len(init_data.regions), chain=False)
        decisions_s = len(test_data.regions) * compute  # a planning hover at every h_max stop
        for objective in job.objectives:
            curve = lawnmower_tiles(test_data, lm_times, objective)
            steps = oracle_curve(test_data, test_context.descent_s, lm_times[-1] + decisions_s, objective)
            margins = [(s.score - curve_at(curve, s.time_s), s.time_s, n) for n, s in enumerate(steps)]
            best = max(margins, key=lambda m: m[0])
            rules = {}
            for name in RULES:
                rule = make(name, settings={"random_state": job.seed, "objective": objective}).fit(init_data, init_context)
                run = tile_mission(rule, test_data, test_context, objective, lm_times[-1], compute)
                rules[name] = {"margin": run.score - curve_at(curve, run.time_s), "time_s": run.time_s,
                               "score": run.score, "descents": run.descents}
            rows.append(RegimeRow(job.weed_free, job.area_ha, job.levels, job.camera, vehicle, objective, job.seed,
                                  job.test, job.init, len(test_data.regions), curve, best[0], best[1], best[2], rules))
    return rows


def sweep(grid: RegimeGrid, out: Path, workers: int = 1, cache_dir: Path | None = None,
          progress: Callable[[int, int], None] | None = None) -> list[RegimeRow]:
    """Every field job (resuming those regimes.jsonl has), rows written as each job finishes."""
    done = read_rows(out / REGIMES_FILE)
    have = {(r.test, r.camera, r.levels) for r in done}
    todo = [j for j in grid.fields() if (j.test, j.camera, j.levels) not in have]
    rows = list(done)
    for k, new in enumerate(_run(todo, workers, cache_dir)):
        rows += new
        write_rows(out / REGIMES_FILE, rows)
        if progress is not None:
            progress(k + 1, len(todo))
    return rows


def _run(jobs: list[FieldJob], workers: int, cache_dir: Path | None) -> Iterable[list[RegimeRow]]:
    if workers > 1:
        try:
            import ray
        except ImportError:
            ray = None
        if ray is not None:
            from sim.experiments.runner import pin_threads

            if not ray.is_initialized():
                ray.init(include_dashboard=False, log_to_driver=False)

            @ray.remote(num_cpus=1)
            def remote(job):
                pin_threads(1)
                return fly_field(job, cache_dir)

            pending = [remote.remote(j) for j in jobs]
            while pending:
                ready, pending = ray.wait(pending)
                yield ray.get(ready[0])
            return
    for job in jobs:
        yield fly_field(job, cache_dir)


def write_rows(path: Path, rows: list[RegimeRow]) -> None:
    from sim.core.io import atomic_path, finite_or_none

    with atomic_path(path) as tmp:
        tmp.write_text("".join(json.dumps(finite_or_none(asdict(r))) + "\n" for r in rows))


def read_rows(path: Path) -> list[RegimeRow]:
    if not path.is_file():
        return []
    return [RegimeRow(**json.loads(line)) for line in path.read_text().splitlines() if line.strip()]


def summary_markdown(rows: list[RegimeRow]) -> str:
    """regimes.md: one line per point, the oracle's margin beside each rule's."""
    from sim.core.objective import OBJECTIVE_NAMES

    lines = ["# The regime map", "",
             "Margins over the lawnmower curve at the mission's own time, on region tiles (planner.tile_mission); "
             "the oracle's is its best over its greedy descents. Rules fitted on the init field only.", "",
             "| objective | camera | levels cm/px | vehicle | weed-free | area ha | regions | oracle margin (at s) | "
             + " | ".join(RULES) + " | best rule share of oracle |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | " + " | ".join("---" for _ in RULES) + " | --- |"]
    for r in sorted(rows, key=lambda r: (r.objective, r.camera, r.levels, r.vehicle, r.weed_free, r.area_ha)):
        name, best = r.best_rule
        share = f"{100 * best / r.oracle_margin:.0f} % ({name})" if r.oracle_margin > 0 and best > 0 else \
            f"none above the curve (best {name})"
        lines.append(f"| {OBJECTIVE_NAMES[r.objective]} | {r.camera} | {r.levels} | {r.vehicle} | {100 * r.weed_free:.0f} % | "
                     f"{r.area_ha:g} | {r.regions} | {r.oracle_margin:+.3f} ({r.oracle_at_s:.0f}) | "
                     + " | ".join(f"{r.rules[n]['margin']:+.3f}" for n in RULES) + f" | {share} |")
    return "\n".join(lines) + "\n"


def plot(rows: list[RegimeRow], path: Path, vehicle: str = "quadrotor") -> None:
    """fig_regimes.png: margin against weed-free share, a line per area; the oracle solid, the best
    rule dashed; a panel per objective (rows) and camera x level range (columns)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.core.objective import OBJECTIVE_NAMES
    from sim.mission.plots import save_figure

    rows = [r for r in rows if r.vehicle == vehicle]
    objectives = sorted({r.objective for r in rows})
    columns = sorted({(r.camera, r.levels) for r in rows})
    areas = sorted({r.area_ha for r in rows})
    colours = dict(zip(areas, plt.cm.viridis([0.15 + 0.7 * i / max(1, len(areas) - 1) for i in range(len(areas))])))
    fig, axes = plt.subplots(len(objectives), len(columns), figsize=(max(8.0, 4.6 * len(columns)), 3.8 * len(objectives)),
                             dpi=110, squeeze=False, sharex=True)
    for i, objective in enumerate(objectives):
        for j, (camera, levels) in enumerate(columns):
            ax = axes[i][j]
            for area in areas:
                pts = sorted((r for r in rows if (r.objective, r.camera, r.levels, r.area_ha) == (objective, camera, levels, area)),
                             key=lambda r: r.weed_free)
                if not pts:
                    continue
                x = [100 * r.weed_free for r in pts]
                ax.plot(x, [r.oracle_margin for r in pts], "-o", color=colours[area], ms=4, label=f"oracle, {area:g} ha")
                ax.plot(x, [r.best_rule[1] for r in pts], "--s", color=colours[area], ms=4, label=f"best rule, {area:g} ha")
            ax.axhline(0.0, color="0.4", lw=0.8)
            ax.axhline(0.02, color="tab:red", lw=0.8, ls=":")
            ax.set_title(f"{OBJECTIVE_NAMES[objective]}: {camera}, {levels} cm/px", fontsize=9)
            ax.set_xlabel("weed-free share of 3 cm/px footprints (%)", fontsize=8)
            ax.set_ylabel(f"margin over the lawnmower curve\n({OBJECTIVE_NAMES[objective]})", fontsize=8)
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=7)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(4, len(labels)), fontsize=7, frameon=False)
    fig.suptitle(f"Where adaptation pays: the oracle's best margin and the best rule's\n"
                 f"(region tiles, {vehicle}; dotted: +0.02; rules fitted on another seed's field)", fontsize=10)
    fig.tight_layout(rect=(0, 0.07, 1, 0.93))
    save_figure(fig, path, tight=False)
