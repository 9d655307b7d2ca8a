"""Replay buffers with one API (``add``, ``sample``, ``update_priorities``) and a factory by name."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from pomsrl.agents.errors import AgentConfigError
from pomsrl.agents.replay.base import ReplayBuffer, ReplaySample, UniformReplay
from pomsrl.agents.replay.prioritized import PrioritizedReplay
from pomsrl.agents.replay.robustness_score import RobustnessScore
from pomsrl.agents.replay.rper import InverseScoreReplay, RankPrioritizedReplay
from pomsrl.agents.replay.stacked import sample_stacked
from pomsrl.agents.replay.storage import TransitionStorage

if TYPE_CHECKING:  # agents.config imports this package for its choice lists
    from pomsrl.agents.config import ReplayConfig

__all__ = [
    "ReplayBuffer",
    "ReplaySample",
    "UniformReplay",
    "PrioritizedReplay",
    "RankPrioritizedReplay",
    "InverseScoreReplay",
    "TransitionStorage",
    "BUFFERS",
    "make_buffer",
    "sample_stacked",
]


def _uniform(cfg: ReplayConfig, storage: TransitionStorage, seed: int, beta_steps: int) -> ReplayBuffer:
    return UniformReplay(storage, seed)


def _per(cfg: ReplayConfig, storage: TransitionStorage, seed: int, beta_steps: int) -> ReplayBuffer:
    return PrioritizedReplay(storage, seed, cfg.alpha, cfg.beta0, beta_steps, cfg.eps)


def _rper(cfg: ReplayConfig, storage: TransitionStorage, seed: int, beta_steps: int) -> ReplayBuffer:
    score = RobustnessScore(cfg.k1, cfg.k2, cfg.k3, cfg.score_norm)
    if cfg.priority == "rank":
        return RankPrioritizedReplay(storage, seed, score, cfg.alpha, cfg.beta0, beta_steps, cfg.resort_every)
    return InverseScoreReplay(storage, seed, score, cfg.alpha, cfg.beta0, beta_steps, cfg.resort_every, cfg.score_floor)


BUFFERS: dict[str, Callable[[ReplayConfig, TransitionStorage, int, int], ReplayBuffer]] = {
    "uniform": _uniform,
    "per": _per,
    "rper": _rper,
}
"""Replay buffers by the name ``[replay] kind`` accepts."""


def make_buffer(
    cfg: ReplayConfig,
    state_shape: tuple[int, ...],
    action_dim: int,
    history: int,
    seed: int,
    beta_steps: int,
    lanes: int = 1,
    gamma: float = 1.0,
) -> ReplayBuffer:
    """Build the buffer ``cfg.kind`` names, with one storage lane per environment.

    ``beta_steps`` is used where cfg.beta_steps is 0; ``gamma`` discounts n-step returns.
    """
    if cfg.kind not in BUFFERS:
        raise AgentConfigError(f"unknown replay kind {cfg.kind!r}; valid: {', '.join(BUFFERS)}")
    storage = TransitionStorage(cfg.capacity, state_shape, action_dim, history, lanes, cfg.n_step, gamma)
    return BUFFERS[cfg.kind](cfg, storage, seed, cfg.beta_steps or beta_steps)
