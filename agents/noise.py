"""Exploration noise added to the actor's action in the normalised action space [-1, 1].

One noise object serves all ``n`` environments of a vector env: each call returns an
``(n, action_dim)`` array, and a correlated noise keeps one state per environment, reset
when that environment starts an episode. Each noise owns a numpy generator so its draws are
reproducible and checkpointable.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from pomsrl.agents.action_factors import per_action_factors
from pomsrl.agents.errors import AgentConfigError


class ActionNoise(ABC):
    """A source of exploration noise, one vector per call; ``reset`` at episode starts."""

    def __init__(self, action_dim: int, sigma: float | np.ndarray, seed: int, n: int = 1) -> None:
        if np.any(np.asarray(sigma) < 0):
            raise AgentConfigError(f"noise standard deviation must be >= 0, got {sigma}")
        self.action_dim = action_dim
        self.sigma = sigma
        """One standard deviation for every action, or one per action (shape (action_dim,))."""
        self.n = n
        self.rng = np.random.default_rng(seed)

    @abstractmethod
    def __call__(self) -> np.ndarray:
        """The next noise, one row per environment (float32, shape (n, action_dim))."""

    def reset(self, env: int) -> None:  # noqa: B027 - a no-op hook: uncorrelated noise has nothing to forget
        """Forget the temporal correlation of environment ``env`` (its new episode)."""

    def state_dict(self) -> dict[str, Any]:
        return {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = state["rng"]


class GaussianNoise(ActionNoise):
    """Independent N(0, sigma^2) per step (RL-Zoo's "normal" noise)."""

    def __call__(self) -> np.ndarray:
        return (self.sigma * self.rng.standard_normal((self.n, self.action_dim))).astype(np.float32)

    def __repr__(self) -> str:
        return f"GaussianNoise(sigma={self.sigma})"


class OrnsteinUhlenbeckNoise(ActionNoise):
    """Temporally correlated noise of the DDPG paper (Lillicrap et al. 2016):
    x <- x + theta (0 - x) dt + sigma sqrt(dt) N(0, 1), starting from 0 each episode."""

    def __init__(
        self, action_dim: int, sigma: float | np.ndarray, seed: int, n: int = 1, theta: float = 0.15, dt: float = 1e-2
    ) -> None:
        super().__init__(action_dim, sigma, seed, n)
        self.theta, self.dt = theta, dt
        self.x = np.zeros((n, action_dim))

    def __call__(self) -> np.ndarray:
        noise = self.rng.standard_normal((self.n, self.action_dim))
        self.x = self.x - self.theta * self.x * self.dt + self.sigma * np.sqrt(self.dt) * noise
        return self.x.astype(np.float32)

    def reset(self, env: int) -> None:
        self.x[env] = 0.0

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "x": self.x.copy()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.x = np.asarray(state["x"], dtype=np.float64).copy()

    def __repr__(self) -> str:
        return f"OrnsteinUhlenbeckNoise(sigma={self.sigma}, theta={self.theta}, dt={self.dt})"


NOISES = {"gaussian": GaussianNoise, "ou": OrnsteinUhlenbeckNoise}


def per_action_sigma(std: float, weights: tuple[float, ...], action_dim: int) -> float | np.ndarray:
    """``std``, or ``std`` times one factor per action (``agent.noise_weights``), checked against
    the environment's action count."""
    if not weights:  # one scalar: the draws stay exactly those of runs before the option
        return std
    return std * np.asarray(per_action_factors("noise_weights", weights, action_dim), dtype=np.float64)
