"""uavsim/AdaptiveSurvey-v0: the paper's decision, at every h_max waypoint, as a gymnasium environment.

    import gymnasium, sim.envs
    env = gymnasium.make("uavsim/AdaptiveSurvey-v0", field="synthetic:3:16x10",
                         init_field="synthetic:4:16x10", gsd_levels_cm=(1.0, 2.0, 3.0), fidelity="replay")

Keyword arguments: config (a MissionConfig) and/or any of its fields (field, init_field,
gsd_levels_cm, objective, camera, vehicle, fusion, compute_time_s, ...), plus:
  fidelity      "flown" (the full simulator: physics, rendering, ERFNet) or "replay" (sim.envs.replay)
  fields        several mission fields: each reset() draws one with the env's np_random
  budget_s      mission time after which an episode is truncated (None: none)
  time_price    reward per second of mission time subtracted from the objective's change (default 0)
  obs_image     also observe the h_max image (uint8)
  grid_shape    the coarse grid of the fused map in the observation (default 8 x 8)
  normalise     pose in field sizes and h_max, time in multiples of the h_max lawnmower's (for learners)
  cache_workers Ray workers building a replay cache (default 1: in this process)

Action: Discrete(L) for L GSD levels: 0 continues, k >= 1 descends to the k-th finest level
(k = 1: the finest). Observation (a Dict):
  summary  crop share, weed share, uncertainty of the h_max image over its region
  map      per grid cell, the shares of its labelled cells the fused map shows as soil, crop, weed, unseen
  pose     x, y, z (m) and yaw (rad) of the capture
  time     mission time used (s) and the share of the budget it is (0 without a budget)
  region   the coverage stop's index, the number of stops, the coverage grid's rows and columns
  image    (obs_image=True) the h_max image
Reward: the change of the mission's objective (sim.core.objective) over the step, minus
time_price times the mission time the step took. An episode ends (terminated) after the last
coverage stop's decision, or is truncated when the budget is spent. info carries the mission time,
images, descents and objective; at the end also "summary", what results.json would hold.
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from planner.decision import Decision
from sim.mission.config import MissionConfig, settings

FIDELITIES = ("flown", "replay")
DEFAULT_GRID = (8, 8)
ENV_DEFAULTS = {"compute_time_s": 0.1}
"""Mission time must not depend on the machine's load: a fixed compute time unless one is given."""


def mission_config(config: MissionConfig | None, overrides: dict[str, Any]) -> MissionConfig:
    """The environment's mission: `config` (default: an adaptive one) with the keyword fields on top."""
    unknown = set(overrides) - set(settings())
    if unknown:
        raise ValueError(f"unknown mission settings {sorted(unknown)} (the fields of sim.mission.config.MissionConfig)")
    base = config if config is not None else MissionConfig(strategy="adaptive-field", **ENV_DEFAULTS)
    return base.replace(**overrides) if overrides else base


def observation_space(levels: int, max_stops: int, grid_shape: tuple[int, int], image_shape: tuple[int, int] | None):
    entries = {
        "summary": spaces.Box(0.0, 1.0, (3,), np.float32),
        "map": spaces.Box(0.0, 1.0, (*grid_shape, 4), np.float32),
        "pose": spaces.Box(-np.inf, np.inf, (4,), np.float32),
        "time": spaces.Box(0.0, np.inf, (2,), np.float32),
        "region": spaces.Box(0, np.iinfo(np.int64).max, (4,), np.int64),
    }
    if image_shape is not None:
        entries["image"] = spaces.Box(0, 255, (*image_shape, 3), np.uint8)
    return spaces.Dict(entries)


def coverage_grid(config: MissionConfig) -> tuple[int, tuple[int, int], tuple[float, float], float]:
    """(stops, (rows, columns), field size (m), the h_max lawnmower's priced time) of the mission."""
    from planner.coverage import coverage_plan
    from planner.route import coverage_rows
    from planner.timing import plan_time_s
    from sim.flight.simulator import CAPTURE_TOLERANCE_M
    from sim.mission.pricing import leg_duration, per_image_s
    from sim.world.field_io import resolve_field

    field = resolve_field(config.field_spec, cache_dir=config.cache_dir)
    plan = coverage_plan(config.camera_model, field.data_mask, config.plan_altitude, margin_m=CAPTURE_TOLERANCE_M,
                         direction_deg=config.sweep_direction_deg(field))
    lawnmower_s = plan_time_s(plan, leg_duration(config.limits), per_image_s(config))
    along = {round(p.x * np.cos(p.yaw) + p.y * np.sin(p.yaw), 6) for p in plan}  # the lanes' columns
    return (len(plan), (coverage_rows(plan)[-1] + 1, len(along)),
            (field.width_m, field.height_m), lawnmower_s)


def map_shares(counts: np.ndarray, grid_shape: tuple[int, int]) -> np.ndarray:
    """G x 4 counts (soil, crop, weed, unseen) -> grid of shares (0 where a cell has no labelled ground)."""
    total = counts.sum(axis=1, keepdims=True)
    shares = np.divide(counts, total, out=np.zeros(counts.shape, np.float64), where=total > 0)
    return shares.reshape(*grid_shape, 4).astype(np.float32)


class AdaptiveSurveyEnv(gym.Env):
    """See the module docstring."""

    metadata = {"render_modes": []}

    def __init__(self, config: MissionConfig | None = None, *, fidelity: str = "replay", fields: list[str] | None = None,
                 budget_s: float | None = None, time_price: float = 0.0, obs_image: bool = False,
                 grid_shape: tuple[int, int] = DEFAULT_GRID, cache_workers: int = 1, normalise: bool = False,
                 **overrides: Any) -> None:
        if fidelity not in FIDELITIES:
            raise ValueError(f"fidelity must be one of {', '.join(FIDELITIES)}, got {fidelity!r}")
        if budget_s is not None and not (budget_s > 0):
            raise ValueError(f"budget_s must be None or > 0 s, got {budget_s!r}")
        if not (np.isfinite(time_price) and time_price >= 0):
            raise ValueError(f"time_price must be a finite value >= 0 per second, got {time_price!r}")
        self.config = mission_config(config, overrides)
        if not self.config.adaptive:
            raise ValueError("AdaptiveSurvey decides at every h_max waypoint: its mission needs at least two GSD levels "
                             "and a decision (strategy other than lawnmower)")
        self.fidelity, self.budget_s, self.time_price = fidelity, budget_s, float(time_price)
        self.obs_image, self.grid_shape = bool(obs_image), tuple(int(g) for g in grid_shape)
        self.normalise = bool(normalise)
        self.field_specs = list(fields) if fields else [self.config.field_spec]
        self.cache_workers = int(cache_workers)
        self._backends: dict[str, Any] = {}
        self._levels = len(self.config.levels)
        first = self._backend(self.field_specs[0])
        self._max_stops = max(self._backend(spec).stops for spec in self.field_specs)
        cam = self.config.camera_model
        self.action_space = spaces.Discrete(self._levels)
        self.observation_space = observation_space(
            self._levels, self._max_stops, self.grid_shape,
            (cam.image_height_px, cam.image_width_px) if self.obs_image else None)
        self._current = first

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        spec = self.field_specs[int(self.np_random.integers(len(self.field_specs)))] if len(self.field_specs) > 1 \
            else self.field_specs[0]
        if options and "field" in options:
            spec = options["field"]
        self._current = self._backend(spec)
        state = self._current.reset(seed)
        self._last_time, self._last_objective = state["time_s"], state["objective"]
        return self._observation(state), self._info(state)

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} is not in {self.action_space}")
        decision = self.decision(int(action))
        state = self._current.step(decision)
        reward = (state["objective"] - self._last_objective) - self.time_price * (state["time_s"] - self._last_time)
        self._last_time, self._last_objective = state["time_s"], state["objective"]
        terminated = bool(state["done"])
        truncated = not terminated and self.budget_s is not None and state["time_s"] >= self.budget_s
        info = self._info(state)
        if terminated or truncated:
            info["summary"] = self._current.summary()
        return self._observation(state), float(reward), terminated, truncated, info

    def close(self) -> None:
        for backend in self._backends.values():
            backend.close()

    # ------------------------------------------------------------------ helpers
    def decision(self, action: int) -> Decision:
        """The Decision an action stands for (0 continue, k descend to the k-th finest level)."""
        if action == 0:
            return Decision(False, None, {"reason": "policy: continue"})
        return Decision(True, self.config.levels.altitudes_m[action - 1], {"reason": f"policy: action {action}"})

    def _backend(self, spec: str):
        if spec not in self._backends:
            config = self.config.replace(field=spec)
            self._backends[spec] = (ReplayBackend(config, self.grid_shape, self.cache_workers) if self.fidelity == "replay"
                                    else FlownBackend(config, self.grid_shape, self.obs_image))
        return self._backends[spec]

    def _observation(self, state: dict) -> dict:
        budget = self.budget_s
        pose, time_s = np.array(state["pose"], np.float64), state["time_s"]
        if self.normalise:  # a learner's inputs of order one, whatever the field
            w, h = self._current.size_m
            pose = pose / np.array([w, h, self.config.levels.h_max, np.pi])
            time_s = time_s / self._current.lawnmower_s
        obs = {
            "summary": np.array(state["summary"], np.float32),
            "map": map_shares(state["grid_counts"], self.grid_shape),
            "pose": pose.astype(np.float32),
            "time": np.array([time_s, state["time_s"] / budget if budget else 0.0], np.float32),
            "region": np.array([state["region"], self._current.stops, *self._current.rows_cols], np.int64),
        }
        if self.obs_image:
            obs["image"] = state["image"]
        return obs

    def _info(self, state: dict) -> dict:
        return {"time_s": state["time_s"], "objective": state["objective"], "images": state["images"],
                "descents": state["descents"], "field": self._current.config.field_spec}


def _class_iou(conf: np.ndarray, c: int) -> float:
    tp = float(conf[c, c])
    union = float(conf[c].sum() + conf[:, c].sum() - tp)
    return tp / union if union > 0 else float("nan")


class FlownBackend:
    """The full simulator (sim.mission.conductor.Mission) behind the environment."""

    def __init__(self, config: MissionConfig, grid_shape: tuple[int, int], obs_image: bool) -> None:
        from sim.mission.conductor import Mission

        self.config, self.grid_shape, self.obs_image = config, grid_shape, obs_image
        self.mission = Mission(config)
        self.stops, self.rows_cols, self.size_m, self.lawnmower_s = coverage_grid(config)

    def reset(self, seed: int | None) -> dict:
        return self._state(self.mission.reset(seed))

    def step(self, decision: Decision) -> dict:
        return self._state(self.mission.step(decision).observation)

    def _state(self, obs) -> dict:
        p = obs.record.pose
        ep = self.mission._require_episode()
        return {"summary": (obs.summary.crop, obs.summary.weed, obs.summary.uncertainty),
                "grid_counts": self.mission.field_map.grid_counts(self.grid_shape),
                "pose": (p.x, p.y, p.z, p.yaw), "time_s": obs.time_s, "objective": obs.objective,
                "region": obs.region_index, "done": obs.done, "images": len(ep.images), "descents": len(ep.descents),
                "image": obs.capture.rgb if self.obs_image else None}

    def summary(self) -> dict:
        from sim.mission.results import MissionSummary

        self.mission.close()
        return MissionSummary.from_result(self.mission.result()).to_dict()

    def close(self) -> None:
        self.mission.close()


class ReplayBackend:
    """The replay fidelity (sim.envs.replay) behind the environment."""

    def __init__(self, config: MissionConfig, grid_shape: tuple[int, int], workers: int) -> None:
        from sim.envs.replay import ReplayCache, ReplayMission

        self.config = config
        self.cache = ReplayCache.load_or_build(config, grid_shape, workers)
        self.replay = ReplayMission(self.cache)
        self.stops, self.rows_cols, self.size_m, self.lawnmower_s = coverage_grid(config)

    def reset(self, seed: int | None) -> dict:
        return self._state(self.replay.reset())

    def step(self, decision: Decision) -> dict:
        return self._state(self.replay.step(decision))

    def _state(self, step) -> dict:
        img = self.cache.coverage[step.region_index]
        return {"summary": (step.summary.crop, step.summary.weed, step.summary.uncertainty),
                "grid_counts": self.replay.grid_counts, "pose": step.pose, "time_s": step.time_s,
                "objective": step.objective, "region": step.region_index, "done": step.done,
                "images": self.replay.images, "descents": self.replay.descents, "image": img.rgb}

    def summary(self) -> dict:
        from sim.core.classes import CLASS_NAMES, WEED
        from sim.core.objective import objective_score

        conf = self.cache.atoms.confusion_
        return {"status": "completed", "fidelity": "replay", "objective": self.config.objective,
                "score": objective_score(conf, self.config.objective), "miou": objective_score(conf, "miou"),
                "miou_interest": objective_score(conf, "interest"),
                "iou": {CLASS_NAMES[c]: objective_score(conf, "weed") if c == WEED else
                        _class_iou(conf, c) for c in CLASS_NAMES},
                "time_s": {"total": self.replay.time_s}, "images": self.replay.images, "descents": self.replay.descents,
                "decisions": list(self.replay.decisions), "config": self.config.to_dict()}

    def close(self) -> None:
        pass
