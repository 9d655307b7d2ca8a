"""The one API every replay buffer offers: ``add``, ``sample``, ``update_priorities``.

Buffers differ only in how they choose slots and weight them; storage and history rebuilding
are shared (:mod:`agents.replay.storage`). A buffer owns its random generator so that its
sampling is reproducible and checkpointable on its own.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, NamedTuple

import numpy as np

from pomsrl.agents.errors import ReplayError
from pomsrl.agents.replay.storage import TransitionStorage


class ReplaySample(NamedTuple):
    """A sampled minibatch: the transitions plus where they came from and how to weight them."""

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    terminated: np.ndarray
    rho: np.ndarray
    indices: np.ndarray  # (B,) int64 slots, to pass back to update_priorities
    weights: np.ndarray  # (B,) float32 importance-sampling weights (all 1 for uniform)
    discounts: np.ndarray | None = None  # (B,) gamma^m of m-step targets (replay.n_step > 1)


class ReplayBuffer(ABC):
    """Base class: stores through a :class:`TransitionStorage`, subclasses choose the slots.

    :param storage: the ring that holds states and transition data.
    :param seed: seed of the buffer's own sampling generator.
    """

    def __init__(self, storage: TransitionStorage, seed: int) -> None:
        self.storage = storage
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return self.storage.n_transitions

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
        rho: float = 0.0,
        lane: int = 0,
    ) -> int:
        """Store a transition (single states, not stacks) of environment ``lane``; returns its slot."""
        slot, lost = self.storage.add(obs, action, reward, next_obs, terminated, truncated, rho, lane)
        if lost >= 0:
            self._forget(lost)
        self._admit(slot)
        return slot

    def sample(self, batch_size: int) -> ReplaySample:
        """Draw ``batch_size`` transitions (with replacement) with their IS weights."""
        if len(self) == 0:
            raise ReplayError("cannot sample from an empty replay buffer: add transitions first")
        slots, weights = self._select(batch_size)
        return ReplaySample(**self.storage.gather(slots)._asdict(), indices=slots, weights=weights)

    def update_priorities(self, indices: np.ndarray, td_errors: np.ndarray) -> None:  # noqa: B027 (deliberate no-op hook)
        """Tell the buffer the new TD errors of sampled slots (ignored by uniform replay)."""

    @abstractmethod
    def _select(self, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        """Choose slots and their float32 IS weights."""

    def _admit(self, slot: int) -> None:  # noqa: B027 (deliberate no-op hook for prioritised subclasses)
        """Hook: a new transition was written at ``slot``."""

    def _forget(self, slot: int) -> None:  # noqa: B027 (deliberate no-op hook for prioritised subclasses)
        """Hook: the transition at ``slot`` was evicted."""

    def state_dict(self) -> dict[str, Any]:
        """Storage, sampling RNG and subclass state (priorities) for checkpoints."""
        return {"storage": self.storage.state_dict(), "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned."""
        self.storage.load_state_dict(state["storage"])
        self.rng.bit_generator.state = state["rng"]

    def nbytes(self) -> int:
        """Bytes of storage plus priority structures."""
        return self.storage.nbytes()


class UniformReplay(ReplayBuffer):
    """Every stored transition equally likely (plain DDPG)."""

    def _select(self, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        storage = self.storage
        filled = storage.filled
        slots = storage.written_slots(self.rng.integers(0, filled, size=batch_size))
        bad = ~storage.is_transition[slots]
        # Final-state slots start no transition (about one per episode): redraw those only.
        while bad.any():
            slots[bad] = storage.written_slots(self.rng.integers(0, filled, size=int(bad.sum())))
            bad = ~storage.is_transition[slots]
        return slots, np.ones(batch_size, dtype=np.float32)
