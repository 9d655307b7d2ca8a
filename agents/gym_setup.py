"""Making the configured Gymnasium environment(s) and mapping actions from [-1, 1] to their bounds."""

from __future__ import annotations

from collections.abc import Callable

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


def make_vector_env(cfg: EnvConfig, n: int) -> gym.vector.SyncVectorEnv:
    """``n`` copies of the configured env stepped together, reset by the caller.

    A Gymnasium ``SyncVectorEnv`` with autoreset disabled: the training loop resets each
    finished environment itself, with the seed of the episode it starts (so every episode is
    reproducible from the run seed, whichever environment runs it). All copies run in this
    process: one step of the car-following env costs ~0.1 ms, far less than a process hop.
    """
    envs = [make_env(cfg) for _ in range(n)]
    return gym.vector.SyncVectorEnv([_made(env) for env in envs], autoreset_mode=gym.vector.AutoresetMode.DISABLED)


def _made(env: gym.Env) -> Callable[[], gym.Env]:
    """A constructor that returns an env made already (so that make errors surface before the vector)."""
    return lambda: env


def boxes(env: gym.Env | gym.vector.VectorEnv) -> tuple[gym.spaces.Box, gym.spaces.Box]:
    """The (single) observation and action spaces of an env that :func:`make_env` accepted, as Boxes."""
    if isinstance(env, gym.vector.VectorEnv):
        spaces = (env.single_observation_space, env.single_action_space)
    else:
        spaces = (env.observation_space, env.action_space)
    observation, action = spaces
    if not (isinstance(observation, gym.spaces.Box) and isinstance(action, gym.spaces.Box)):
        raise AgentConfigError(f"DDPG needs Box observation and action spaces, got {observation} and {action}")
    return observation, action


class ActionScaler:
    """Affine map between the agent's [-1, 1] and the env's [low, high] (per dimension)."""

    def __init__(self, space: gym.spaces.Box) -> None:
        self.low = space.low.astype(np.float64)
        self.half_range = (space.high.astype(np.float64) - self.low) / 2.0
        self.dtype = space.dtype

    def to_env(self, action: np.ndarray) -> np.ndarray:
        return (self.low + (np.asarray(action, dtype=np.float64) + 1.0) * self.half_range).astype(self.dtype)
