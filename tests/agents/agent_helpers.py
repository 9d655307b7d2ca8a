"""Helpers of the training tests: a tiny config, a Pendulum that reports rho, row comparison,
a training process killed with SIGKILL."""

import json
import math
import os
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
from process_waits import wait_while_running

from pomsrl.agents.config import RunConfig, config_from_dict


class PendulumWithRho(gym.Wrapper):
    """Pendulum reporting info["rho"] = robustness of "cos(theta) > 0" (upright half), a stand-in
    for an attached monitor, and optionally a NaN reward from step ``nan_after`` on, or a NaN rho
    every ``nan_rho_every`` steps (as after a failed monitor update)."""

    spec_horizon_steps = 2
    """As a monitor of a spec with a 2-step horizon would state it (h = 3)."""

    def __init__(self, env: gym.Env, nan_after: int = -1, nan_rho_every: int = 0) -> None:
        super().__init__(env)
        self.nan_after = nan_after
        self.nan_rho_every = nan_rho_every
        self.steps = 0
        self.log: list[tuple[float, float]] = []
        """(reward, rho) of every step, as the environment reported them."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.steps += 1
        info = {**info, "rho": float(obs[0])}  # obs[0] = cos(theta)
        if self.nan_rho_every and self.steps % self.nan_rho_every == 0:
            info["rho"] = math.nan
        if 0 <= self.nan_after <= self.steps:
            reward = math.nan
        self.log.append((float(reward), info["rho"]))
        return obs, reward, terminated, truncated, info


gym.register("tests/PendulumRho-v0", entry_point=lambda **kw: PendulumWithRho(gym.make("Pendulum-v1"), **kw))


def tiny(algo: str = "ddpg", **sections) -> RunConfig:
    """A config that trains in about a second: small nets, few steps."""
    values = {
        "algo": algo,
        "env": {"id": "tests/PendulumRho-v0"},
        "agent": {"actor_hidden": [16, 16], "critic_hidden": [16, 16], "batch_size": 16},
        "replay": {"capacity": 5000, "resort_every": 50},
        "train": {
            "total_steps": 600,
            "learning_starts": 100,
            "checkpoint_every": 200,
            "eval_episodes": 1,
            "progress": False,
        },
    }
    for name, value in sections.items():
        if isinstance(value, dict):
            values[name] = {**values.get(name, {}), **value}
        else:
            values[name] = value
    return config_from_dict(values)


def comparable(rows):
    """Metric rows without wall-clock columns."""
    return [{k: v for k, v in row.items() if k != "steps_per_s"} for row in rows]


def same_rows(a, b):
    """Rows equal, NaN equal to NaN."""
    assert len(a) == len(b)
    for x, y in zip(comparable(a), comparable(b)):
        assert x.keys() == y.keys()
        for key in x:
            both_nan = isinstance(x[key], float) and math.isnan(x[key]) and math.isnan(y[key])
            assert both_nan or x[key] == y[key], (key, x[key], y[key])


HELPERS = Path(__file__).resolve().parent
REPO = HELPERS.parents[1]
CHILD_PYTHONPATH = os.pathsep.join(map(str, [HELPERS, HELPERS.parent, REPO]))
"""What a ``pomsrl`` child needs to import these helpers (the env id ``agent_helpers:...``), and tests/
for the modules they import (process_waits)."""


def metrics_rows(run_dir: Path, kind: str = "train") -> list[dict]:
    """The rows of ``kind`` in a run's metrics.jsonl, without the kind column."""
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return [{k: v for k, v in row.items() if k != "kind"} for row in rows if row["kind"] == kind]


def kill_9_when(arguments: list[str], ready: Callable[[], bool], seconds: float) -> None:
    """Run ``python -m pomsrl ARGUMENTS`` (these helpers importable, for the env id) and SIGKILL it
    once ``ready()`` holds; fails if it ends first or makes no progress within ``seconds``.

    The supervised training under it dies a moment later (the kernel's parent-death signal); a
    resume started at once waits for it on the run folder's claim (``pomsrl.folder_claim.PATIENCE_S``).
    """
    env = {**os.environ, "PYTHONPATH": CHILD_PYTHONPATH}
    child = subprocess.Popen(
        [sys.executable, "-m", "pomsrl", *arguments],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )

    def output() -> str:  # only a dead child's: reading a live one's would wait for it to end
        return f": {child.communicate()[1]}" if child.poll() is not None else ""

    try:
        wait_while_running(ready, "the moment to kill it", child, seconds, output=output, poll_s=0.02)
        child.send_signal(signal.SIGKILL)
        assert child.wait(10) == -signal.SIGKILL
    finally:
        child.kill()
