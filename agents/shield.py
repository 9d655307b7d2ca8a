"""The optional safety shield hook (the paper's "enforced execution"), off by default.

A shield sees the agent's observation (the h-history) and its proposed normalised action and
returns the action to execute, clamped into a safe set where it must be. The training loop and
evaluation count every step where the executed action differs from the proposal and report the
count separately. Shields are registered by name (``[train] shield = "NAME"``) by the package
that knows the environment's safe set; the car-following case study registers
``"car-following"`` (:mod:`pomsrl.carfollowing.shield`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from pomsrl.agents.errors import AgentConfigError


class Shield(Protocol):
    def __call__(self, observation: np.ndarray, action: np.ndarray) -> np.ndarray:
        """Return the action to execute (in [-1, 1]); the proposal itself when it is safe."""
        ...


ShieldFactory = Callable[[Any], Shield]
"""Builds a shield for an environment (given ``env.unwrapped``)."""

SHIELDS: dict[str, ShieldFactory] = {}
"""Registered shields by the name ``[train] shield`` accepts."""


def register_shield(name: str, factory: ShieldFactory) -> None:
    """Make ``[train] shield = name`` build a shield with ``factory(env.unwrapped)``."""
    SHIELDS[name] = factory


def make_shield(name: str, env: Any) -> Shield | None:
    """The shield named ``name`` for ``env`` (None for ""), refused by name if unknown."""
    if not name:
        return None
    if name not in SHIELDS:
        raise AgentConfigError(
            f"unknown shield {name!r}; registered: {', '.join(SHIELDS) or 'none'} (a shield is registered by the "
            "package of its environment, e.g. pomsrl.carfollowing; name the env as 'module:Id' to import it)"
        )
    return SHIELDS[name](env.unwrapped)


def shielded(shield: Shield | None, observation: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, bool]:
    """Apply ``shield`` if any; returns (executed action, whether the shield intervened)."""
    if shield is None:
        return action, False
    safe = np.asarray(shield(observation, action), dtype=np.float32)
    return safe, not np.array_equal(safe, action)
