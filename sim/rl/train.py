"""PPO on the replay fidelity of uavsim/AdaptiveSurvey-v0, over training fields only.

The reward is the change of the mission's objective minus a price of time: the slope of the
init field's lawnmower curve where it leaves h_max (the field-gain rule's price, in whole-field
units), so an episode's return is the final objective minus that price times the mission time:
what puts a mission above the lawnmower curve. The learner sees the environment's normalised
observation (summary, coarse map, pose, time), without the region index and the image, and a
reward scaled by REWARD_SCALE. Training checkpoints every `checkpoint_steps` and resumes from the
newest checkpoint in its folder; the model and a metadata file (fields, settings, steps, wall
time, CPU) are written at the end.
"""
from __future__ import annotations

import json
import platform
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

REWARD_SCALE = 100.0
"""A descent moves a field's objective by about 1e-3 .. 1e-2: times 100 for PPO's value function."""
KEEP = ("summary", "map", "pose", "time")


@dataclass
class TrainingSpec:
    """What the policy is trained on (training fields only) and how long."""

    fields: list[str]
    init_field: str
    gsd_levels_cm: tuple[float, ...]
    objective: str = "miou"
    camera: str = "weedmap-tile"
    vehicle: str = "quadrotor"
    compute_time_s: float = 0.1
    timesteps: int = 200_000
    envs: int = 4
    seed: int = 0
    checkpoint_steps: int = 20_000
    time_price: float | None = None  # None: the init field's lawnmower chord (time_price_of)
    ppo: dict[str, Any] = field(default_factory=lambda: {"n_steps": 256, "batch_size": 256, "gamma": 0.999,
                                                         "learning_rate": 3e-4, "ent_coef": 0.01})

    def config(self):
        from sim.mission.config import MissionConfig

        return MissionConfig(strategy="adaptive-field", field=self.fields[0], init_field=self.init_field,
                             gsd_levels_cm=self.gsd_levels_cm, objective=self.objective, camera=self.camera,
                             vehicle=self.vehicle, compute_time_s=self.compute_time_s)


def time_price_of(config) -> float:
    """The objective per second of mission time (whole field) at which flying the init field
    lower pays off fastest: its lawnmower curve's steepest chord from h_max."""
    from perception.inference import Segmenter
    from perception.weights import weights_for_bands
    from planner.field_gain import field_gain_price
    from sim.mission.offline_init import initialisation_data
    from sim.mission.pricing import pricing_context
    from sim.world.field_io import resolve_field

    init = resolve_field(config.init_field, cache_dir=config.cache_dir)
    data, _ = initialisation_data(init, config.levels, Segmenter(weights_for_bands(init.bands)), config.renderer,
                                  config.cache_dir)
    context = pricing_context(config, init, len(data.regions), chain=False)
    return field_gain_price(data, context.lawnmower_extra(), config.objective) / len(data.regions)


def make_env(spec: TrainingSpec, time_price: float, fidelity: str = "replay", fields: list[str] | None = None):
    """The learner's environment: AdaptiveSurvey normalised, filtered to KEEP, reward scaled."""
    import gymnasium as gym

    import sim.envs  # noqa: F401 - registers the environments

    env = gym.make("uavsim/AdaptiveSurvey-v0", config=spec.config(), fidelity=fidelity,
                   fields=fields or spec.fields, time_price=time_price, normalise=True)
    env = gym.wrappers.FilterObservation(env, list(KEEP))
    return gym.wrappers.TransformReward(env, lambda r: REWARD_SCALE * r)


def train(spec: TrainingSpec, out: Path, log=print) -> Path:
    """Train (resuming from out/checkpoints), save out/model.zip and out/model.json."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CheckpointCallback

    from sim.core.machine import cpu_description
    from stable_baselines3.common.vec_env import DummyVecEnv

    out.mkdir(parents=True, exist_ok=True)
    price = spec.time_price if spec.time_price is not None else time_price_of(spec.config())
    log(f"rl: time price {price:.3e} objective/s; building the replay caches of {len(spec.fields)} fields")
    t0 = time.perf_counter()
    for f in spec.fields:  # each cache once, before the vector envs copy the settings
        make_env(spec, price, fields=[f]).close()
    cache_s = time.perf_counter() - t0
    venv = DummyVecEnv([lambda k=k: make_env(spec, price) for k in range(spec.envs)])
    venv.seed(spec.seed)
    checkpoints = sorted((out / "checkpoints").glob("ppo_*_steps.zip"), key=lambda p: int(p.stem.split("_")[1]))
    if checkpoints:
        model = PPO.load(checkpoints[-1], env=venv, device="cpu")
        log(f"rl: resuming from {checkpoints[-1].name}")
    else:
        model = PPO("MultiInputPolicy", venv, seed=spec.seed, device="cpu", verbose=0, **spec.ppo)
    remaining = max(0, spec.timesteps - model.num_timesteps)
    t1, cpu1 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=remaining, reset_num_timesteps=False,
                callback=CheckpointCallback(max(1, spec.checkpoint_steps // spec.envs), str(out / "checkpoints"), "ppo"))
    model.save(out / "model.zip")
    meta = {"spec": asdict(spec), "time_price_per_s": price, "timesteps": int(model.num_timesteps),
            "train_wall_s": round(time.perf_counter() - t1, 1), "train_cpu_s": round(time.process_time() - cpu1, 1),
            "cache_wall_s": round(cache_s, 1), "machine": f"{platform.machine()} {cpu_description()}",
            "reward_scale": REWARD_SCALE, "observation": list(KEEP)}
    (out / "model.json").write_text(json.dumps(meta, indent=1))
    venv.close()
    return out / "model.zip"


class LearnedPolicy:
    """A trained model acting on the learner's observation (deterministic actions)."""

    def __init__(self, model_path: Path) -> None:
        from stable_baselines3 import PPO

        self.model = PPO.load(model_path, device="cpu")
        self.meta = json.loads(Path(model_path).with_suffix(".json").read_text())

    def act(self, obs: dict) -> int:
        action, _ = self.model.predict(obs, deterministic=True)
        return int(action)
