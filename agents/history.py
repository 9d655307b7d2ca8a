"""The h-history of states, rebuilt by index (DESIGN.md "Memory").

The h-MDP agent acts on the last h states s^h_t = (s_{t-h+1}, ..., s_t). Storing that stack for
every transition would make the replay buffer h times larger (h = 41 by default), so both the
replay buffer and the acting path store each state once, in a ring, and rebuild the stack from
absolute positions at the moment it is needed, the way frame-stacking buffers do.

Padding at an episode start: positions before the episode's first state repeat that first state,
so s^h_0 = (s_0, ..., s_0). Where the ring has already overwritten the episode's first state (only
the oldest transitions of a full replay buffer), the oldest state still stored is repeated instead.

:func:`history_positions` is the single implementation both paths use.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pomsrl.agents.errors import AgentConfigError

SPEC_HISTORY = 0
"""``agent.history = 0``: h follows from the environment's specification (see :func:`resolve_history`)."""


def resolve_history(history: int, env: Any) -> int:
    """h for a run: ``history`` itself, or for :data:`SPEC_HISTORY` the spec's horizon + 1.

    An environment (or a wrapper) with an online monitor states the horizon of its specification
    in steps as ``spec_horizon_steps`` (the h-MDP needs hrz(phi) steps of the past plus the present, DESIGN.md);
    h is computed from it, never typed.
    """
    if history != SPEC_HISTORY:
        return history
    try:
        horizon = env.get_wrapper_attr("spec_horizon_steps")
    except AttributeError:
        raise AgentConfigError(
            f"agent.history = {SPEC_HISTORY} takes h from the environment's specification, but "
            f"{env} states no spec_horizon_steps; set agent.history to a number of states"
        ) from None
    return int(horizon) + 1


def history_positions(end: np.ndarray, first: np.ndarray, h: int) -> np.ndarray:
    """Absolute positions of the h states ending at ``end``, clamped below at ``first``.

    :param end: shape (B,), absolute position of the newest state of each stack.
    :param first: shape (B,), absolute position of the oldest state each stack may use
        (its episode's first state, or the oldest state still stored).
    :param h: history length (1 gives just ``end``).
    :return: shape (B, h) int64 positions, oldest first; map them to ring slots with ``% capacity``.
    """
    offsets = np.arange(1 - h, 1, dtype=np.int64)
    return np.maximum(end[:, None] + offsets[None, :], first[:, None])


class RollingHistory:
    """The acting path's small ring of the last h states of the current episode.

    :param state_shape: shape of one state as the environment returns it.
    :param h: history length; the stacked observation has shape (h * prod(state_shape),).
    """

    def __init__(self, state_shape: tuple[int, ...], h: int) -> None:
        self.h = h
        self._ring = np.zeros((h, *state_shape), dtype=np.float32)
        self._end = -1
        self._first = 0

    def reset(self, state: np.ndarray) -> np.ndarray:
        """Start a new episode at ``state``; returns the padded stack s^h_0."""
        self._end += 1
        self._first = self._end
        return self.push(state, advance=False)

    def push(self, state: np.ndarray, advance: bool = True) -> np.ndarray:
        """Append the next state of the episode; returns the stack ending at it (flattened)."""
        if advance:
            self._end += 1
        self._ring[self._end % self.h] = state
        return self.stacked()

    def stacked(self) -> np.ndarray:
        """The current stack, oldest state first, flattened to one vector."""
        positions = history_positions(np.array([self._end]), np.array([self._first]), self.h)[0]
        return self._ring[positions % self.h].reshape(-1)
