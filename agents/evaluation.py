"""Evaluation: a deterministic policy on fixed seeds, several environments side by side.

Episode j always resets with ``eval_episode_seed(root, j)``, so every evaluation of a run (and
of different runs, and of the baselines) sees the same start states. The environments take
the episodes in order and the policy acts on all running ones at once (one batched forward
pass per step); which environment runs which episode does not change its result.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from pomsrl.agents.episode import FAILURES, OUTCOMES, EpisodeStats, is_termination, outcome, read_rho
from pomsrl.agents.gym_setup import ActionScaler, boxes
from pomsrl.agents.history import RollingHistory
from pomsrl.agents.seeding import eval_episode_seed
from pomsrl.agents.shield import Shield, shielded

Policy = Callable[[np.ndarray], np.ndarray]
"""Normalised actions (k, action_dim) for stacked observations (k, h * state_dim)."""


class EpisodePolicy(ABC):
    """A policy told which environment each row comes from and when an episode starts there.

    For policies with per-environment state (a warm-started optimiser, an oracle that reads the
    environment's true state and the episode's future): :func:`evaluate_policy` calls
    :meth:`start` right after it resets environment ``index`` and :meth:`act` with the
    environments of the rows. A plain :data:`Policy` needs neither.
    """

    @abstractmethod
    def start(self, index: int, env: gym.Env) -> None:
        """Environment ``index`` (``env``) has just been reset for a new episode."""

    @abstractmethod
    def act(self, observations: np.ndarray, indices: np.ndarray) -> np.ndarray:
        """Normalised actions (k, action_dim) for the rows of ``observations`` from environments ``indices``."""

    def diagnostics(self) -> Mapping[str, float]:
        """Extra figures for the evaluation's summary (e.g. solve times); none by default."""
        return {}


def evaluate_policy(
    envs: Sequence[gym.Env],
    policy: Policy | EpisodePolicy,
    *,
    history: int,
    episodes: int | Sequence[int],
    eval_seed: int,
    rho_key: str = "rho",
    shield: Shield | None = None,
    trajectories: list[dict[str, np.ndarray]] | None = None,
    signals: Callable[[gym.Env], Sequence[float]] | None = None,
) -> list[dict[str, Any]]:
    """Run the evaluation episodes of ``policy`` and return one metrics row per episode, in order.

    ``episodes`` is a count n (episodes 0..n-1) or the list of episode numbers to run; episode
    j resets with ``eval_episode_seed(eval_seed, j)`` and its row says ``"episode": j``.
    If ``trajectories`` is a list, one dict per episode (in episode order) with per-step
    ``reward``, ``rho`` (NaN where absent) and ``action`` (as executed, normalised) is
    appended to it, for plots; with ``signals`` (a function of the environment giving the
    values to keep after a reset and after each step) also ``signals``, one row per sample
    (the first from the reset), for offline analyses such as clause attribution.
    """
    first = envs[0]
    observation_space, action_space = boxes(first)
    scaler = ActionScaler(action_space)
    rolling = RollingHistory(observation_space.shape, history, len(envs))
    env_id = first.spec.id if first.spec else type(first.unwrapped).__name__
    numbers = list(range(episodes)) if isinstance(episodes, int) else [int(j) for j in episodes]
    stats: dict[int, EpisodeStats] = {}
    steps: dict[int, list[tuple[float, float, np.ndarray]]] = {}
    recorded: dict[int, list[Sequence[float]]] = {}
    running: dict[int, int] = {}  # environment -> position in numbers
    next_episode = 0

    def start(env: int) -> None:
        nonlocal next_episode
        state, _ = envs[env].reset(seed=eval_episode_seed(eval_seed, numbers[next_episode]))
        rolling.reset(env, state)
        if isinstance(policy, EpisodePolicy):
            policy.start(env, envs[env])
        running[env] = next_episode
        stats[next_episode], steps[next_episode] = EpisodeStats(episode=numbers[next_episode]), []
        if signals is not None:
            recorded[next_episode] = [tuple(signals(envs[env]))]
        next_episode += 1

    for env in range(min(len(envs), len(numbers))):
        start(env)
    while running:
        active = np.array(sorted(running))
        observations = rolling.stacked()[active]
        chosen = policy.act(observations, active) if isinstance(policy, EpisodePolicy) else policy(observations)
        proposals = np.clip(chosen, -1.0, 1.0).astype(np.float32)
        for row, env in enumerate(active.tolist()):
            episode = running[env]
            action, intervened = shielded(shield, observations[row], proposals[row])
            state, reward, terminated, truncated, info = envs[env].step(scaler.to_env(action))
            rho = read_rho(info, rho_key, False, env_id)
            ended_by = outcome(info, terminated, truncated)
            stats[episode].record(float(reward), rho, intervened, ended_by)
            steps[episode].append((float(reward), math.nan if rho is None else rho, action))
            if signals is not None:
                recorded[episode].append(tuple(signals(envs[env])))
            rolling.push(state[None], np.array([env]))
            if ended_by is not None:
                del running[env]
                if next_episode < len(numbers):
                    start(env)
    if trajectories is not None:
        for episode in range(len(numbers)):
            rewards, rhos, actions = zip(*steps[episode])
            trajectory = {"reward": np.array(rewards), "rho": np.array(rhos), "action": np.array(actions)}
            if signals is not None:
                trajectory["signals"] = np.array(recorded[episode], dtype=np.float64)
            trajectories.append(trajectory)
    return [stats[episode].row() for episode in range(len(numbers))]


def summarise(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Mean and std of returns, the means of the per-step rates, and the outcome counts.

    ``violating_episodes``: episodes with rho < 0 on at least one step (a violation rate > 0).
    ``terminations``: episodes the environment ended itself (collisions and leaving the road, or a
    task's own ends such as the cart-pole's ``pole_fell``); ``failures``: episodes cut short by a
    failing FMU or monitor (:data:`~pomsrl.agents.episode.FAILURES`).
    """
    returns = np.array([row["return"] for row in rows])

    def mean(key: str) -> float:
        values = [row[key] for row in rows if not (isinstance(row[key], float) and math.isnan(row[key]))]
        return float(np.mean(values)) if values else math.nan

    return {
        "return_mean": float(returns.mean()),
        "violating_episodes": float(sum(row["violation_rate"] > 0 for row in rows)),
        "return_std": float(returns.std()),
        "rho_mean": mean("rho_mean"),
        "violation_rate": mean("violation_rate"),
        **{f"{name}s" if name == "collision" else name: float(sum(row[name] for row in rows)) for name in OUTCOMES},
        "terminations": float(sum(is_termination(row["ended_by"]) for row in rows)),
        "failures": float(sum(row["ended_by"] in FAILURES for row in rows)),
        "shield_interventions": float(sum(row["shield_interventions"] for row in rows)),
        "episodes": float(len(rows)),
    }
