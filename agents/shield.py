"""The optional safety shield hook (the paper's "enforced execution"), off by default.

A shield sees the agent's observation (the h-history) and its proposed normalised action and
returns the action to execute, clamped into a safe set where it must be. The training loop and
evaluation count every step where the executed action differs from the proposal and report the
count separately. The car-following safe set (from the safe-distance expressions) plugs in here
later; any callable with this signature works.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Shield(Protocol):
    def __call__(self, observation: np.ndarray, action: np.ndarray) -> np.ndarray:
        """Return the action to execute (in [-1, 1]); the proposal itself when it is safe."""
        ...


def shielded(shield: Shield | None, observation: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, bool]:
    """Apply ``shield`` if any; returns (executed action, whether the shield intervened)."""
    if shield is None:
        return action, False
    safe = np.asarray(shield(observation, action), dtype=np.float32)
    return safe, not np.array_equal(safe, action)
