"""Evaluation: the deterministic policy on fixed evaluation seeds, separate from training seeds."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from pomsrl.agents.episode import EpisodeStats, read_rho
from pomsrl.agents.gym_setup import ActionScaler
from pomsrl.agents.history import RollingHistory
from pomsrl.agents.seeding import eval_episode_seed
from pomsrl.agents.shield import Shield, shielded


def evaluate_policy(
    env: gym.Env,
    policy: Callable[[np.ndarray], np.ndarray],
    *,
    history: int,
    episodes: int,
    eval_seed: int,
    rho_key: str = "rho",
    shield: Shield | None = None,
    trajectories: list[dict[str, np.ndarray]] | None = None,
) -> list[dict[str, Any]]:
    """Run ``episodes`` episodes of ``policy`` (normalised actions) and return one row per episode.

    Episode j always resets with ``eval_episode_seed(eval_seed, j)``, so every evaluation of a
    run (and of different runs) sees the same start states. If ``trajectories`` is a list, one
    dict per episode with per-step ``reward``, ``rho`` (NaN where absent) and ``action`` (as
    executed, normalised) is appended to it, for plots.
    """
    scaler = ActionScaler(env.action_space)
    rolling = RollingHistory(env.observation_space.shape, history)
    env_id = env.spec.id if env.spec else type(env).__name__
    rows = []
    for j in range(episodes):
        state, _ = env.reset(seed=eval_episode_seed(eval_seed, j))
        obs = rolling.reset(state)
        stats = EpisodeStats(episode=j)
        steps: list[tuple[float, float, np.ndarray]] = []
        while True:
            action, intervened = shielded(shield, obs, policy(obs))
            state, reward, terminated, truncated, info = env.step(scaler.to_env(action))
            rho = read_rho(info, rho_key, False, env_id)
            stats.record(reward, rho, info, intervened)
            steps.append((float(reward), math.nan if rho is None else rho, action))
            obs = rolling.push(state)
            if terminated or truncated:
                break
        rows.append(stats.row())
        if trajectories is not None:
            rewards, rhos, actions = zip(*steps)
            trajectories.append({"reward": np.array(rewards), "rho": np.array(rhos), "action": np.array(actions)})
    return rows


def summarise(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Mean and std of returns and the means of the other per-episode numbers."""
    returns = np.array([row["return"] for row in rows])

    def mean(key: str) -> float:
        values = [row[key] for row in rows if not (isinstance(row[key], float) and math.isnan(row[key]))]
        return float(np.mean(values)) if values else math.nan

    return {
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std()),
        "rho_mean": mean("rho_mean"),
        "violation_rate": mean("violation_rate"),
        "collisions": float(sum(row["collisions"] for row in rows)),
        "shield_interventions": float(sum(row["shield_interventions"] for row in rows)),
        "episodes": float(len(rows)),
    }
