"""Transition storage: every state once, in one ring per environment, with histories rebuilt by index.

Layout: the storage has one *lane* per environment of a vector env, each a ring of
``capacity // lanes`` slots, so that the states of one episode are consecutive in their lane
(several environments step in turn, so one shared ring would interleave their episodes). Slot
``j`` of a lane holds one state and, if that state starts a stored transition, the action,
shaped reward, robustness and termination flag of the step taken from it. The next state of a
transition is the state in the following slot; at an episode end the final next state gets a
slot of its own that starts no transition. So a transition costs about one state, plus one
extra state per episode, and s^h / s'^h are rebuilt with
:func:`pomsrl.agents.history.history_slots` (padding documented there).

A *slot number* names a slot of the whole storage: ``lane * lane_capacity + j``; the
prioritised buffers keep their priorities by slot number. Positions are absolute within a
lane (they count every slot ever written there); ``position % lane_capacity`` is the ring
slot. Each slot remembers the absolute position of its episode's first state.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from pomsrl.agents.errors import ReplayError
from pomsrl.agents.history import history_slots


class Transitions(NamedTuple):
    """A gathered batch, ready for an update (numpy, float32 unless noted)."""

    observations: np.ndarray  # (B, h * state_dim): s^h
    actions: np.ndarray  # (B, action_dim)
    rewards: np.ndarray  # (B,): the reward the agent learns from (shaped when eta != 0)
    next_observations: np.ndarray  # (B, h * state_dim): s'^h
    terminated: np.ndarray  # (B,) float32, 1.0 where s' is terminal (no bootstrap)
    rho: np.ndarray  # (B,) robustness term after the step (0 where the env reports none)
    discounts: np.ndarray | None = None  # (B,) gamma^m of an m-step target; None: one step, gamma


class TransitionStorage:
    """Lanes of states and transition data for one replay buffer.

    :param capacity: number of slots in all (transitions plus one final state per stored
        episode), split evenly over the lanes.
    :param state_shape: shape of one environment state.
    :param action_dim: length of the action vector.
    :param history: h, the number of states stacked into one observation (1 = plain MDP).
    :param lanes: one per environment that adds transitions (the vector env's ``num_envs``).
    :param n_step: rewards summed into one transition's target (n-step returns; 1 = the
        one-step transition). An n-step transition ends early where its episode does.
    :param gamma: discount of the n-step sum (unused at ``n_step = 1``).
    """

    _ARRAYS = ("states", "actions", "rewards", "rho", "terminated", "is_transition", "episode_first")
    _COUNTERS = ("next", "last", "in_episode", "episode_first_current")

    def __init__(
        self,
        capacity: int,
        state_shape: tuple[int, ...],
        action_dim: int,
        history: int,
        lanes: int = 1,
        n_step: int = 1,
        gamma: float = 1.0,
    ) -> None:
        if lanes < 1:
            raise ReplayError(f"replay storage needs at least one lane (environment), got {lanes}")
        if capacity < 2 * lanes:
            raise ReplayError(f"replay capacity must be at least 2 slots per environment, got {capacity} for {lanes}")
        if history < 1:
            raise ReplayError(f"history length h must be >= 1, got {history}")
        if n_step < 1:
            raise ReplayError(f"replay.n_step must be >= 1 (rewards per target), got {n_step}")
        self.n_step, self.gamma = n_step, gamma
        self.lanes = lanes
        self.lane_capacity = capacity // lanes
        self.capacity = self.lane_capacity * lanes
        self.state_shape = tuple(state_shape)
        self.action_dim = action_dim
        self.history = history
        self.states = np.zeros((self.capacity, *self.state_shape), dtype=np.float32)
        self.actions = np.zeros((self.capacity, action_dim), dtype=np.float32)
        self.rewards = np.zeros(self.capacity, dtype=np.float32)
        self.rho = np.zeros(self.capacity, dtype=np.float32)
        self.terminated = np.zeros(self.capacity, dtype=bool)
        self.is_transition = np.zeros(self.capacity, dtype=bool)
        self.episode_first = np.zeros(self.capacity, dtype=np.int64)
        # Per lane: absolute position where the next state goes, of the newest written slot,
        # whether slot `next` already holds the current state, and the episode's first position.
        self.next = np.zeros(lanes, dtype=np.int64)
        self.last = np.full(lanes, -1, dtype=np.int64)
        self.in_episode = np.zeros(lanes, dtype=bool)
        self.episode_first_current = np.zeros(lanes, dtype=np.int64)
        self.n_transitions = 0

    @property
    def filled(self) -> int:
        """Number of slots that have been written at least once, over all lanes."""
        return int(np.minimum(self.last + 1, self.lane_capacity).sum())

    def lane_filled(self) -> np.ndarray:
        """Written slots per lane."""
        return np.minimum(self.last + 1, self.lane_capacity)

    def written_slots(self, draws: np.ndarray) -> np.ndarray:
        """Map integers in [0, filled) onto the written slot numbers, lane after lane."""
        filled = self.lane_filled()
        starts = np.cumsum(filled) - filled
        lanes = np.searchsorted(np.cumsum(filled), draws, side="right")
        return lanes * self.lane_capacity + (draws - starts[lanes])

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
        rho: float,
        lane: int = 0,
    ) -> tuple[int, int]:
        """Store one transition of the current episode of ``lane``.

        :return: (slot of the new transition, slot whose transition was lost to make room for
            ``next_obs``, or -1); prioritised buffers drop the lost slot from their order.
        """
        position = int(self.next[lane])
        if not self.in_episode[lane]:
            self.episode_first_current[lane] = position
            self._write_state(lane, position, obs)
        slot = self._slot(lane, position)
        self.actions[slot] = action
        self.rewards[slot] = reward
        self.rho[slot] = rho
        self.terminated[slot] = terminated
        self.episode_first[slot] = self.episode_first_current[lane]
        if not self.is_transition[slot]:
            self.n_transitions += 1
        self.is_transition[slot] = True
        lost = self._write_state(lane, position + 1, next_obs)
        ended = terminated or truncated
        self.next[lane] = position + (2 if ended else 1)
        self.in_episode[lane] = not ended
        return slot, lost

    def _slot(self, lane: int, position: int) -> int:
        return lane * self.lane_capacity + position % self.lane_capacity

    def _write_state(self, lane: int, position: int, state: np.ndarray) -> int:
        """Write a state that starts no transition (yet); returns the slot whose transition it evicted."""
        slot = self._slot(lane, position)
        lost = -1
        if self.is_transition[slot]:
            self.is_transition[slot] = False
            self.n_transitions -= 1
            lost = slot
        self.states[slot] = state
        self.episode_first[slot] = self.episode_first_current[lane]
        self.last[lane] = max(self.last[lane], position)
        return lost

    def stacks(
        self,
        lanes: np.ndarray,
        ends: np.ndarray,
        firsts: np.ndarray,
        steps: np.ndarray | None = None,
        out: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Flattened h-histories s^h ending at absolute positions ``ends`` and s'^h ending ``steps``
        later (None: one later; at most ``n_step``), new arrays or written into ``out`` (two
        C-contiguous float32 arrays of the result's shape, returned then).

        Both come from one gather of a window of h + n_step states per transition, since s'^h is
        s^h shifted by ``steps`` states (the clamp at ``firsts`` is the same): half the indexing
        of two separate gathers (256 transitions at h = 41: 0.31 ms at n = 1, 0.44 ms at n = 3).
        :return: two arrays of shape (B, h * state_size).
        """
        h, span, count = self.history, self.n_step, len(ends)
        slots = history_slots(ends + span, firsts, h + span, self.lane_capacity)
        # np.take along axis 0 copies whole rows: 5x faster than fancy indexing at h = 41 (0.33 -> 0.06 ms).
        window = np.take(self.states, slots + (lanes * self.lane_capacity)[:, None], axis=0)
        flat = window.reshape(count, h + span, -1)
        if out is None:
            observations, following = flat[:, :h].reshape(count, -1), flat[:, span:].reshape(count, -1)
        else:
            observations, following = out
            for target, part in ((observations, flat[:, :h]), (following, flat[:, span:])):
                shape = (count, part.shape[1] * part.shape[2])
                if not target.flags.c_contiguous or target.shape != shape:
                    raise ReplayError(f"stacks: out arrays must be C-contiguous of shape {shape}, got {target.shape}")
                target.reshape(part.shape)[...] = part
        if steps is not None:  # transitions whose episode ends within n steps (fancy indexing only for those)
            short = np.flatnonzero(steps < span)
            rows = flat[short[:, None], steps[short, None] + np.arange(h)[None, :]]
            following[short] = rows.reshape(len(short), h * flat.shape[2])
        return observations, following

    def gather(self, slots: np.ndarray, out: Transitions | None = None) -> Transitions:
        """Rebuild s^h, a, r, s'^h, terminated, rho for transition slots (n-step: r summed and s'^h
        taken over up to ``n_step`` transitions, with their discounts).

        ``out``: arrays of the result's shapes and dtypes (C-contiguous; ``discounts`` given
        exactly where ``n_step > 1``) to write the batch into instead of new ones, e.g. one
        member's rows of a stacked batch; it is returned filled.
        """
        if not np.all(self.is_transition[slots]):
            bad = slots[~self.is_transition[slots]][:5].tolist()
            raise ReplayError(f"slots {bad} hold no stored transition (evicted or never written)")
        lanes, local = np.divmod(slots, self.lane_capacity)
        last = self.last[lanes]
        ends = last - (last - local) % self.lane_capacity  # the newest position mapping to each slot
        firsts = np.maximum(self.episode_first[slots], last - self.lane_capacity + 1)
        if self.n_step == 1:
            rewards, terminated, steps = self.rewards[slots], self.terminated[slots], None
        else:
            rewards, terminated, steps = self._n_step_returns(slots, local)
        if out is not None:
            return self._gather_into(out, slots, lanes, ends, firsts, rewards, terminated, steps)
        observations, next_observations = self.stacks(lanes, ends, firsts, steps)
        return Transitions(
            observations=observations,
            actions=self.actions[slots],
            rewards=rewards,
            next_observations=next_observations,
            terminated=terminated.astype(np.float32),
            rho=self.rho[slots],
            discounts=None if steps is None else (self.gamma**steps).astype(np.float32),
        )

    def _gather_into(
        self,
        out: Transitions,
        slots: np.ndarray,
        lanes: np.ndarray,
        ends: np.ndarray,
        firsts: np.ndarray,
        rewards: np.ndarray,
        terminated: np.ndarray,
        steps: np.ndarray | None,
    ) -> Transitions:
        if (out.discounts is None) != (steps is None):
            raise ReplayError(f"gather: out.discounts must be given exactly where n_step > 1 (n_step = {self.n_step})")
        self.stacks(lanes, ends, firsts, steps, out=(out.observations, out.next_observations))
        np.take(self.actions, slots, axis=0, out=out.actions)
        out.rewards[...] = rewards
        out.terminated[...] = terminated
        np.take(self.rho, slots, out=out.rho)
        if out.discounts is not None and steps is not None:
            out.discounts[...] = self.gamma**steps
        return out

    def _n_step_returns(self, slots: np.ndarray, local: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """sum_k gamma^k r_{t+k} over the next m <= n transitions of each slot's episode, whether
        the m-th one terminated, and m.

        The transition at position t + k continues the one at t + k - 1 if t + k holds a
        stored transition: an episode that ended (terminated or at its time limit) left its
        final state in a slot that starts no transition, and the newest state of a lane (its
        running episode's) starts none yet, so the walk never passes it into the ring's
        previous lap. ``local`` is each slot's place in its lane (``slots`` modulo the lane capacity).
        """
        rewards = self.rewards[slots].astype(np.float64)
        terminated = self.terminated[slots].copy()
        steps = np.ones(len(slots), dtype=np.int64)
        going = np.ones(len(slots), dtype=bool)
        for k in range(1, self.n_step):
            slot = slots + k - self.lane_capacity * (local + k >= self.lane_capacity)  # k places on, in the lane
            going &= self.is_transition[slot]
            rewards += np.where(going, self.gamma**k * self.rewards[slot], 0.0)
            terminated = np.where(going, self.terminated[slot], terminated)
            steps += going
        return rewards.astype(np.float32), terminated, steps

    def written_states(self) -> np.ndarray:
        """Every state written so far and still held, lane after lane: (filled, *state_shape)."""
        held = np.arange(self.lane_capacity)[None, :] < self.lane_filled()[:, None]
        return self.states[held.ravel()]

    def valid_slots(self) -> np.ndarray:
        """Slots that currently start a transition (O(capacity); for re-sorting and checks)."""
        return np.flatnonzero(self.is_transition)

    def nbytes(self) -> int:
        """Bytes held by the ring arrays."""
        return sum(getattr(self, name).nbytes for name in self._ARRAYS)

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly; only the written part of each lane is kept."""
        n = int(self.lane_filled().max())
        state: dict[str, Any] = {}
        for name in self._ARRAYS:
            array = getattr(self, name)
            state[name] = array.reshape(self.lanes, self.lane_capacity, *array.shape[1:])[:, :n].copy()
        state.update({name: getattr(self, name).copy() for name in self._COUNTERS})
        state.update(capacity=self.capacity, lanes=self.lanes, n_transitions=self.n_transitions)
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned (same capacity, lanes and shapes)."""
        if (state["capacity"], state["lanes"]) != (self.capacity, self.lanes):
            raise ReplayError(
                f"replay state has capacity {state['capacity']} in {state['lanes']} lanes, this buffer "
                f"{self.capacity} in {self.lanes}"
            )
        for name in self._ARRAYS:
            array = getattr(self, name)
            saved = np.asarray(state[name])
            array.reshape(self.lanes, self.lane_capacity, *array.shape[1:])[:, : saved.shape[1]] = saved
        for name in self._COUNTERS:
            getattr(self, name)[:] = state[name]
        self.n_transitions = int(state["n_transitions"])
