"""Making the configured Gymnasium environment and mapping actions from [-1, 1] to its bounds."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from pomsrl.agents.config import EnvConfig
from pomsrl.agents.errors import AgentConfigError


def make_env(cfg: EnvConfig) -> gym.Env:
    """``gymnasium.make`` the configured id, checking the spaces DDPG needs (Box in, Box out)."""
    kwargs = dict(cfg.kwargs)
    if cfg.max_episode_steps:
        kwargs["max_episode_steps"] = cfg.max_episode_steps
    try:
        env = gym.make(cfg.id, **kwargs)
    except (gym.error.Error, ImportError) as error:
        raise AgentConfigError(
            f"env.id {cfg.id!r} could not be made ({error}); use a registered Gymnasium id, or "
            f'"module:Id" to import the module that registers it'
        ) from error
    if not isinstance(env.action_space, gym.spaces.Box):
        raise AgentConfigError(f"env {cfg.id!r} has action space {env.action_space}; DDPG needs a Box")
    if not isinstance(env.observation_space, gym.spaces.Box):
        raise AgentConfigError(f"env {cfg.id!r} has observation space {env.observation_space}; DDPG needs a Box")
    if not np.all(np.isfinite(env.action_space.low) & np.isfinite(env.action_space.high)):
        raise AgentConfigError(f"env {cfg.id!r} has an unbounded action space; DDPG needs finite bounds")
    return env


class ActionScaler:
    """Affine map between the agent's [-1, 1] and the env's [low, high] (per dimension)."""

    def __init__(self, space: gym.spaces.Box) -> None:
        self.low = space.low.astype(np.float64)
        self.half_range = (space.high.astype(np.float64) - self.low) / 2.0
        self.dtype = space.dtype

    def to_env(self, action: np.ndarray) -> np.ndarray:
        return (self.low + (np.asarray(action, dtype=np.float64) + 1.0) * self.half_range).astype(self.dtype)
