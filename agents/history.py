"""The h-history of states, rebuilt by index (DESIGN.md "Memory").

The h-MDP agent acts on the last h states s^h_t = (s_{t-h+1}, ..., s_t). Storing that stack for
every transition would make the replay buffer h times larger (h = 41 by default), so both the
replay buffer and the acting path store each state once, in a ring, and rebuild the stack from
absolute positions at the moment it is needed, the way frame-stacking buffers do.

Padding at an episode start: positions before the episode's first state repeat that first state,
so s^h_0 = (s_0, ..., s_0). Where the ring has already overwritten the episode's first state (only
the oldest transitions of a full replay buffer), the oldest state still stored is repeated instead.

:func:`history_slots` is the single implementation both paths use.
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


def history_slots(end: np.ndarray, first: np.ndarray, h: int, ring: int) -> np.ndarray:
    """Ring slots of the h states ending at absolute position ``end``, clamped below at ``first``.

    :param end: shape (B,), absolute position of the newest state of each stack.
    :param first: shape (B,), absolute position of the oldest state each stack may use
        (its episode's first state, or the oldest state still stored).
    :param h: history length (1 gives just ``end``).
    :param ring: slots in the ring the positions map to (absolute position p lives in p % ring);
        at least h.
    :return: shape (B, h) int64 slots, oldest state first.

    The same as ``max(end - k, first) % ring`` for k = h - 1 .. 0, with one division per stack
    instead of one per state (the replay buffer's gather of 256 windows of 44 states: 0.36 -> 0.31 ms
    per batch): a stack spans at most h <= ring positions, so each slot is the slot of
    ``end`` moved back by at most h - 1, wrapped once.
    """
    behind = np.maximum(np.arange(1 - h, 1, dtype=np.int64)[None, :], (first - end)[:, None])
    slots = (end % ring)[:, None] + behind
    slots[slots < 0] += ring
    return slots


class RollingHistory:
    """The acting path's small rings of the last h states of each environment's current episode.

    :param state_shape: shape of one state as the environment returns it.
    :param h: history length; a stacked observation has shape (h * prod(state_shape),).
    :param n: environments (rows); each starts its episodes on its own.
    """

    def __init__(self, state_shape: tuple[int, ...], h: int, n: int = 1) -> None:
        self.h, self.n = h, n
        self._ring = np.zeros((n, h, *state_shape), dtype=np.float32)
        self._end = np.full(n, -1, dtype=np.int64)
        self._first = np.zeros(n, dtype=np.int64)

    def reset(self, env: int, state: np.ndarray) -> None:
        """Start a new episode of environment ``env`` at ``state`` (its stack is s^h_0 = (s_0, ..., s_0))."""
        self._end[env] += 1
        self._first[env] = self._end[env]
        self._ring[env, self._end[env] % self.h] = state

    def push(self, states: np.ndarray, envs: np.ndarray | None = None) -> None:
        """Append the next state of each environment in ``envs`` (default: all, one row each)."""
        rows = np.arange(self.n) if envs is None else np.asarray(envs)
        self._end[rows] += 1
        self._ring[rows, self._end[rows] % self.h] = states

    def stacked(self) -> np.ndarray:
        """The current stacks, one row per environment, oldest state first, flattened: (n, h * d)."""
        slots = history_slots(self._end, self._first, self.h, self.h)
        return self._ring[np.arange(self.n)[:, None], slots].reshape(self.n, -1)

    def state(self) -> dict[str, np.ndarray]:
        return {"ring": self._ring.copy(), "end": self._end.copy(), "first": self._first.copy()}

    def load(self, state: dict[str, np.ndarray]) -> None:
        self._ring[:] = state["ring"]
        self._end[:] = state["end"]
        self._first[:] = state["first"]
