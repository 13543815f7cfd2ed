"""uavsim/FreeSurvey-v0: informative path planning on a 3D lattice of waypoints under a mission-time
budget (the setting of Rückin et al.'s ipp-rl), flown or replayed.

The lattice is every level's coverage plan over the field's data: at each GSD level the waypoints
whose footprints tile the field at that altitude. An episode starts at the first waypoint of the
coarsest level (taken off to and imaged there); each action picks the next lattice waypoint, which
the UAV flies to (a rest-to-rest leg), images, segments and fuses into the map. The episode ends
(terminated) once the mission time reaches the budget. Keyword arguments as for
uavsim/AdaptiveSurvey-v0 (config and its fields, fidelity, budget_s, time_price, grid_shape,
cache_workers), budget_s defaulting to twice the coarsest lawnmower's priced time.

Action: Discrete(N) over the lattice (N waypoints, coarsest level first). Observation (a Dict):
summary (the last image's crop, weed and uncertainty over its footprint), map (as AdaptiveSurvey's),
pose, time (used, share of the budget), visited (which waypoints were imaged).

Replay: every lattice waypoint imaged once by the full simulator (the lawnmower of each level,
flown), the map replayed over their atoms; a leg's time is its Ruckig duration plus the median
settling of the cached flights' legs (flown minus Ruckig). Flown: the full simulator
(Mission.start / Mission.visit).
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sim.envs.adaptive import DEFAULT_GRID, FIDELITIES, map_shares, mission_config
from sim.mission.config import MissionConfig


def lattice(config: MissionConfig):
    """Every level's coverage plan, coarsest first: [(level index, Pose)]."""
    from planner.coverage import coverage_plan
    from sim.flight.simulator import CAPTURE_TOLERANCE_M
    from sim.world.field_io import resolve_field

    field = resolve_field(config.field_spec, cache_dir=config.cache_dir)
    points = []
    direction = config.sweep_direction_deg(field)
    for k in reversed(range(len(config.levels))):
        h = config.levels.altitudes_m[k]
        points += [(k, p) for p in coverage_plan(config.camera_model, field.data_mask, h, margin_m=CAPTURE_TOLERANCE_M,
                                                 direction_deg=direction)]
    return points


class FreeSurveyEnv(gym.Env):
    """See the module docstring."""

    metadata = {"render_modes": []}

    def __init__(self, config: MissionConfig | None = None, *, fidelity: str = "replay", budget_s: float | None = None,
                 time_price: float = 0.0, grid_shape: tuple[int, int] = DEFAULT_GRID, cache_workers: int = 1,
                 **overrides: Any) -> None:
        if fidelity not in FIDELITIES:
            raise ValueError(f"fidelity must be one of {', '.join(FIDELITIES)}, got {fidelity!r}")
        self.config = mission_config(config, overrides)
        self.fidelity, self.time_price = fidelity, float(time_price)
        self.grid_shape = tuple(int(g) for g in grid_shape)
        self.points = lattice(self.config)
        self.backend = (FreeReplay(self.config, self.points, self.grid_shape, cache_workers) if fidelity == "replay"
                        else FreeFlown(self.config, self.points, self.grid_shape))
        self.budget_s = float(budget_s) if budget_s is not None else 2.0 * self.backend.coarsest_lawnmower_s()
        if not (self.budget_s > 0):
            raise ValueError(f"budget_s must be > 0 s, got {budget_s!r}")
        n = len(self.points)
        self.action_space = spaces.Discrete(n)
        self.observation_space = spaces.Dict({
            "summary": spaces.Box(0.0, 1.0, (3,), np.float32),
            "map": spaces.Box(0.0, 1.0, (*self.grid_shape, 4), np.float32),
            "pose": spaces.Box(-np.inf, np.inf, (4,), np.float32),
            "time": spaces.Box(0.0, np.inf, (2,), np.float32),
            "visited": spaces.MultiBinary(n),
        })

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.visited = np.zeros(len(self.points), np.int8)
        state = self.backend.reset(seed, 0)
        self.visited[0] = 1
        self._last = state
        return self._observation(state), self._info(state)

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} is not in {self.action_space}")
        state = self.backend.visit(int(action))
        self.visited[int(action)] = 1
        reward = (state["objective"] - self._last["objective"]) - self.time_price * (state["time_s"] - self._last["time_s"])
        self._last = state
        terminated = state["time_s"] >= self.budget_s
        info = self._info(state)
        if terminated:
            info["summary"] = self.backend.summary()
        return self._observation(state), float(reward), bool(terminated), False, info

    def close(self) -> None:
        self.backend.close()

    def _observation(self, state: dict) -> dict:
        return {"summary": np.array(state["summary"], np.float32), "map": map_shares(state["grid_counts"], self.grid_shape),
                "pose": np.array(state["pose"], np.float32),
                "time": np.array([state["time_s"], state["time_s"] / self.budget_s], np.float32),
                "visited": self.visited.copy()}

    def _info(self, state: dict) -> dict:
        return {"time_s": state["time_s"], "objective": state["objective"], "images": int(self.visited.sum())}


class FreeFlown:
    """The full simulator flying wherever the policy says."""

    def __init__(self, config: MissionConfig, points, grid_shape) -> None:
        from sim.mission.conductor import Mission

        self.config, self.points, self.grid_shape = config, points, grid_shape
        self.mission = Mission(config.replace(strategy="lawnmower", lawnmower_gsd_cm=None))

    def coarsest_lawnmower_s(self) -> float:
        from sim.mission.pricing import leg_duration, per_image_s
        from planner.timing import plan_time_s

        plan = [p for k, p in self.points if k == len(self.config.levels) - 1]
        return plan_time_s(plan, leg_duration(self.config.limits), per_image_s(self.config))

    def reset(self, seed, first: int) -> dict:
        self.mission.start(seed)
        return self.visit(first)

    def visit(self, index: int) -> dict:
        record = self.mission.visit(self.points[index][1])
        p = record.pose
        return {"summary": (record.crop, record.weed, record.uncertainty), "pose": (p.x, p.y, p.z, p.yaw),
                "time_s": self.mission.time_s, "objective": self.mission.objective(),
                "grid_counts": self.mission.field_map.grid_counts(self.grid_shape)}

    def summary(self) -> dict:
        from sim.mission.results import MissionSummary

        self.mission.close()
        return MissionSummary.from_result(self.mission.result()).to_dict()

    def close(self) -> None:
        self.mission.close()


class FreeReplay:
    """The lattice's images, flown once (one lawnmower per level), replayed."""

    def __init__(self, config: MissionConfig, points, grid_shape, workers: int) -> None:
        from sim.envs.replay import LatticeCache
        from sim.mission.pricing import leg_duration

        self.config, self.points = config, points
        self.cache = LatticeCache.load_or_build(config, grid_shape, workers)
        if self.cache.images != len(points):
            raise ValueError(f"replay lattice of {self.cache.images} images for {len(points)} waypoints: rebuild the cache")
        self.leg_s = leg_duration(config.limits)
        self.compute_s = float(config.compute_time_s)
        self._legs: dict[tuple[int, int], float] = {}

    def coarsest_lawnmower_s(self) -> float:
        return self.cache.coarsest_lawnmower_s

    def reset(self, seed, first: int) -> dict:
        self.cache.atoms.reset()
        self.at, self.time_s = first, self.cache.takeoff_s + self.compute_s
        self.cache.atoms.add(first)
        return self._state(first)

    def visit(self, index: int) -> dict:
        key = (self.at, index)
        if key not in self._legs:
            a, b = self.points[self.at][1].position, self.points[index][1].position
            self._legs[key] = (self.leg_s(a, b) + self.cache.settle_s) if a != b else 0.0
        self.time_s += self._legs[key] + self.compute_s
        self.at = index
        self.cache.atoms.add(index)
        return self._state(index)

    def _state(self, index: int) -> dict:
        from sim.core.objective import objective_score

        img = self.cache.coverage[index]
        return {"summary": img.summary, "pose": img.pose, "time_s": self.time_s,
                "objective": objective_score(self.cache.atoms.confusion_, self.config.objective),
                "grid_counts": self.cache.atoms.grid_counts_}

    def summary(self) -> dict:
        from sim.core.objective import objective_score

        conf = self.cache.atoms.confusion_
        return {"status": "completed", "fidelity": "replay", "objective": self.config.objective,
                "score": objective_score(conf, self.config.objective), "miou": objective_score(conf, "miou"),
                "time_s": {"total": self.time_s}, "config": self.config.to_dict()}

    def close(self) -> None:
        pass
