"""Transition storage: every state once, in a ring, with histories rebuilt by index.

Layout: slot ``j`` of the ring holds one state and, if that state starts a stored transition,
the action, shaped reward, robustness and termination flag of the step taken from it. The next
state of a transition is the state in the following slot; at an episode end the final next
state gets a slot of its own that starts no transition. So a transition costs about one state,
plus one extra state per episode, and s^h / s'^h are rebuilt with
:func:`agents.history.history_positions` (padding documented there).

Positions are absolute (they count every slot ever written); ``position % capacity`` is the
ring slot. Each slot remembers the absolute position of its episode's first state.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from pomsrl.agents.errors import ReplayError
from pomsrl.agents.history import history_positions


class Transitions(NamedTuple):
    """A gathered batch, ready for an update (numpy, float32 unless noted)."""

    observations: np.ndarray  # (B, h * state_dim): s^h
    actions: np.ndarray  # (B, action_dim)
    rewards: np.ndarray  # (B,): the reward the agent learns from (shaped when eta != 0)
    next_observations: np.ndarray  # (B, h * state_dim): s'^h
    terminated: np.ndarray  # (B,) float32, 1.0 where s' is terminal (no bootstrap)
    rho: np.ndarray  # (B,) robustness after the step (0 where the env reports none)


class TransitionStorage:
    """Ring of states and transition data for one replay buffer.

    :param capacity: number of slots (transitions plus one final state per stored episode).
    :param state_shape: shape of one environment state.
    :param action_dim: length of the action vector.
    :param history: h, the number of states stacked into one observation (1 = plain MDP).
    """

    _ARRAYS = ("states", "actions", "rewards", "rho", "terminated", "is_transition", "episode_first")

    def __init__(self, capacity: int, state_shape: tuple[int, ...], action_dim: int, history: int) -> None:
        if capacity < 2:
            raise ReplayError(f"replay capacity must be at least 2 slots, got {capacity}")
        if history < 1:
            raise ReplayError(f"history length h must be >= 1, got {history}")
        self.capacity = capacity
        self.state_shape = tuple(state_shape)
        self.action_dim = action_dim
        self.history = history
        self.states = np.zeros((capacity, *self.state_shape), dtype=np.float32)
        self.actions = np.zeros((capacity, action_dim), dtype=np.float32)
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.rho = np.zeros(capacity, dtype=np.float32)
        self.terminated = np.zeros(capacity, dtype=bool)
        self.is_transition = np.zeros(capacity, dtype=bool)
        self.episode_first = np.zeros(capacity, dtype=np.int64)
        self._next = 0  # absolute position where the next episode's first state goes
        self._last = -1  # absolute position of the newest written slot
        self._in_episode = False  # whether slot _next already holds the current state
        self._episode_first = 0
        self.n_transitions = 0

    @property
    def filled(self) -> int:
        """Number of ring slots that have been written at least once."""
        return min(self._last + 1, self.capacity)

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
        rho: float,
    ) -> tuple[int, int]:
        """Store one transition of the current episode.

        :return: (slot of the new transition, slot whose transition was lost to make room for
            ``next_obs``, or -1); prioritised buffers drop the lost slot from their order.
        """
        if not self._in_episode:
            self._episode_first = self._next
            self._write_state(self._next, obs)
        slot = self._next % self.capacity
        self.actions[slot] = action
        self.rewards[slot] = reward
        self.rho[slot] = rho
        self.terminated[slot] = terminated
        self.episode_first[slot] = self._episode_first
        if not self.is_transition[slot]:
            self.n_transitions += 1
        self.is_transition[slot] = True
        lost = self._write_state(self._next + 1, next_obs)
        ended = terminated or truncated
        self._next += 2 if ended else 1
        self._in_episode = not ended
        return slot, lost

    def _write_state(self, position: int, state: np.ndarray) -> int:
        """Write a state that starts no transition (yet); returns the slot whose transition it evicted."""
        slot = position % self.capacity
        lost = -1
        if self.is_transition[slot]:
            self.is_transition[slot] = False
            self.n_transitions -= 1
            lost = slot
        self.states[slot] = state
        self.episode_first[slot] = self._episode_first
        self._last = max(self._last, position)
        return lost

    def absolute(self, slots: np.ndarray) -> np.ndarray:
        """Absolute positions of ring slots (each slot holds the newest position mapping to it)."""
        return self._last - (self._last - slots) % self.capacity

    def stacks(self, ends: np.ndarray, firsts: np.ndarray) -> np.ndarray:
        """Flattened h-histories ending at absolute positions ``ends`` (shape (B, h * state_size))."""
        positions = history_positions(ends, firsts, self.history) % self.capacity
        return self.states[positions].reshape(len(ends), -1)

    def gather(self, slots: np.ndarray) -> Transitions:
        """Rebuild s^h, a, r, s'^h, terminated, rho for transition slots."""
        if not np.all(self.is_transition[slots]):
            bad = slots[~self.is_transition[slots]][:5].tolist()
            raise ReplayError(f"slots {bad} hold no stored transition (evicted or never written)")
        ends = self.absolute(slots)
        oldest = self._last - self.capacity + 1
        firsts = np.maximum(self.episode_first[slots], oldest)
        return Transitions(
            observations=self.stacks(ends, firsts),
            actions=self.actions[slots],
            rewards=self.rewards[slots],
            next_observations=self.stacks(ends + 1, firsts),
            terminated=self.terminated[slots].astype(np.float32),
            rho=self.rho[slots],
        )

    def valid_slots(self) -> np.ndarray:
        """Slots that currently start a transition (O(capacity); for re-sorting and checks)."""
        return np.flatnonzero(self.is_transition)

    def nbytes(self) -> int:
        """Bytes held by the ring arrays."""
        return sum(getattr(self, name).nbytes for name in self._ARRAYS)

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly; only the written part of the ring is kept."""
        n = self.filled
        state: dict[str, Any] = {name: getattr(self, name)[:n].copy() for name in self._ARRAYS}
        state.update(
            capacity=self.capacity,
            next=self._next,
            last=self._last,
            in_episode=self._in_episode,
            episode_first_current=self._episode_first,
            n_transitions=self.n_transitions,
        )
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned (same capacity and shapes)."""
        if state["capacity"] != self.capacity:
            raise ReplayError(f"replay state has capacity {state['capacity']}, this buffer {self.capacity}")
        n = len(state["states"])
        for name in self._ARRAYS:
            getattr(self, name)[:n] = state[name]
        self._next = int(state["next"])
        self._last = int(state["last"])
        self._in_episode = bool(state["in_episode"])
        self._episode_first = int(state["episode_first_current"])
        self.n_transitions = int(state["n_transitions"])
