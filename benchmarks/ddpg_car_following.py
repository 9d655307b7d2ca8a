"""DDPG on the car-following env: env steps/s alone, training steps/s, and env share of training.

The issue's budget: env stepping (FMUs + monitor) at most 5% of training time. Both agents use
the default 400-300 networks, batch 256, one update per step; the env runs in-process with
``history = 1`` (each state once) and the agent stacks h states itself (h = 41 for pom-sddpg).
The env's ``step`` is timed inside the training loop by a thin wrapper.

Run: ``python -m benchmarks.ddpg_car_following`` (about two minutes; needs the built FMUs).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from benchmarks.report import write_report

ENV = {"id": "pomsrl/CarFollowing-v0"}
STEPS, LEARNING_STARTS = 1500, 300


class TimedStep(gym.Wrapper):
    """Adds up the wall time spent inside ``env.step``."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.seconds = 0.0

    def step(self, action):
        started = time.perf_counter()
        try:
            return self.env.step(action)
        finally:
            self.seconds += time.perf_counter() - started


def _env_steps_per_s(steps: int = 3000) -> float:
    from pomsrl.agents.config import EnvConfig
    from pomsrl.agents.gym_setup import make_env

    env = make_env(EnvConfig(id=ENV["id"], kwargs={}))
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    started = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - started)


def _training(algo: str, history: int) -> dict[str, float]:
    from pomsrl.agents.config import config_from_dict
    from pomsrl.agents.training import Trainer

    cfg = config_from_dict(
        {
            "algo": algo,
            "env": ENV,
            "agent": {"history": history},
            "train": {"total_steps": STEPS, "learning_starts": LEARNING_STARTS, "progress": False},
        }
    )
    with tempfile.TemporaryDirectory() as folder:
        trainer = Trainer(cfg, Path(folder))
        trainer.env = TimedStep(trainer.env)
        while trainer.step < LEARNING_STARTS:  # warm-up with random actions, not timed
            trainer.run_episode()
        trainer.env.seconds, first = 0.0, trainer.step
        started = time.perf_counter()
        while trainer.step < STEPS:
            trainer.run_episode()
        elapsed = time.perf_counter() - started
        steps = trainer.step - first
        return {
            "train_steps_per_s": steps / elapsed,
            "env_share": trainer.env.seconds / elapsed,
            "episodes": float(trainer.episode),
        }


def main() -> None:
    rows = [{"run": "env only (random actions)", "steps_per_s": _env_steps_per_s(), "env_share": 1.0}]
    for algo, history in (("ddpg", 1), ("pom-sddpg", 41)):
        result = _training(algo, history)
        rows.append(
            {
                "run": f"train {algo} (h = {history})",
                "steps_per_s": result["train_steps_per_s"],
                "env_share": result["env_share"],
            }
        )
    write_report("ddpg_car_following", rows, steps=STEPS, learning_starts=LEARNING_STARTS, env=ENV)


if __name__ == "__main__":
    main()
