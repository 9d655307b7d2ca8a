"""Replay buffers with one API (``add``, ``sample``, ``update_priorities``) and a factory by name."""

from __future__ import annotations

from typing import TYPE_CHECKING

from agents.errors import AgentConfigError
from agents.replay.base import ReplayBuffer, ReplaySample, UniformReplay
from agents.replay.prioritized import PrioritizedReplay
from agents.replay.robustness_score import RobustnessScore
from agents.replay.rper import InverseScoreReplay, RankPrioritizedReplay
from agents.replay.storage import TransitionStorage

if TYPE_CHECKING:  # agents.config imports this package for its choice lists
    from agents.config import ReplayConfig

__all__ = [
    "ReplayBuffer",
    "ReplaySample",
    "UniformReplay",
    "PrioritizedReplay",
    "RankPrioritizedReplay",
    "InverseScoreReplay",
    "TransitionStorage",
    "make_buffer",
]


def make_buffer(
    cfg: ReplayConfig,
    state_shape: tuple[int, ...],
    action_dim: int,
    history: int,
    seed: int,
    beta_steps: int,
) -> ReplayBuffer:
    """Build the buffer ``cfg.kind`` names; ``beta_steps`` is used where cfg.beta_steps is 0."""
    storage = TransitionStorage(cfg.capacity, state_shape, action_dim, history)
    steps = cfg.beta_steps or beta_steps
    if cfg.kind == "uniform":
        return UniformReplay(storage, seed)
    if cfg.kind == "per":
        return PrioritizedReplay(storage, seed, cfg.alpha, cfg.beta0, steps, cfg.eps)
    if cfg.kind == "rper":
        score = RobustnessScore(cfg.k1, cfg.k2, cfg.k3, cfg.reward_norm)
        if cfg.priority == "rank":
            return RankPrioritizedReplay(storage, seed, score, cfg.alpha, cfg.beta0, steps, cfg.resort_every)
        return InverseScoreReplay(
            storage, seed, score, cfg.alpha, cfg.beta0, steps, cfg.resort_every, cfg.score_floor
        )
    raise AgentConfigError(f"unknown replay kind {cfg.kind!r}; valid: uniform, per, rper")
