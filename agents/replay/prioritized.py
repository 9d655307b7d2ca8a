"""Proportional prioritised replay (Schaul et al. 2016, section 3.3 and Algorithm 1).

P(i) = p_i^alpha / sum_k p_k^alpha with p_i = |delta_i| + eps. New transitions enter at the
largest priority seen so far, so every one is replayed at least about once. Importance weights
w_i = (n * P(i))^-beta / max_j w_j, the max taken over the whole buffer (the smallest stored
priority, kept in a min tree), with beta annealed linearly from beta0 to 1 over ``beta_steps``
calls to :meth:`sample`. Sampling is stratified: the total is cut into B equal segments and one
value is drawn uniformly in each.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pomsrl.agents.errors import ReplayError
from pomsrl.agents.replay.base import ReplayBuffer
from pomsrl.agents.replay.segment_tree import MinTree, SumTree, set_leaves
from pomsrl.agents.replay.storage import TransitionStorage


def annealed_beta(beta0: float, samples: int, beta_steps: int) -> float:
    """beta grows linearly from beta0 to 1 over beta_steps samples, then stays at 1."""
    if beta_steps <= 0:
        return 1.0
    return beta0 + (1.0 - beta0) * min(1.0, samples / beta_steps)


class PrioritizedReplay(ReplayBuffer):
    """Proportional PER over a sum tree.

    :param alpha: priority exponent (0 = uniform).
    :param beta0: initial IS exponent.
    :param beta_steps: number of sample() calls over which beta reaches 1.
    :param eps: added to |delta| so no transition gets probability 0.
    """

    def __init__(
        self,
        storage: TransitionStorage,
        seed: int,
        alpha: float = 0.6,
        beta0: float = 0.4,
        beta_steps: int = 100_000,
        eps: float = 1e-6,
    ) -> None:
        super().__init__(storage, seed)
        if alpha < 0 or not 0 <= beta0 <= 1 or eps <= 0:
            raise ReplayError(
                f"PER needs alpha >= 0, 0 <= beta0 <= 1 and eps > 0; got alpha={alpha}, beta0={beta0}, eps={eps}"
            )
        self.alpha, self.beta0, self.beta_steps, self.eps = alpha, beta0, beta_steps, eps
        self.sums = SumTree(storage.capacity)
        self.mins = MinTree(storage.capacity)
        self.max_priority = 1.0  # in p units (before the alpha power)
        self.samples = 0

    @property
    def beta(self) -> float:
        """The IS exponent the next sample() uses."""
        return annealed_beta(self.beta0, self.samples, self.beta_steps)

    def _set(self, slots: np.ndarray, priorities: np.ndarray) -> None:
        values = priorities**self.alpha
        set_leaves((self.sums, self.mins), slots, (values, values))

    def _admit(self, slot: int) -> None:
        value = self.max_priority**self.alpha
        self.sums.set_one(slot, value)
        self.mins.set_one(slot, value)

    def _forget(self, slot: int) -> None:
        self.sums.set_one(slot, 0.0)
        self.mins.set_one(slot, np.inf)

    def priorities_from_td(self, indices: np.ndarray, td_errors: np.ndarray) -> np.ndarray:
        """p_i before the alpha power; subclasses score differently."""
        return np.abs(td_errors).astype(np.float64) + self.eps

    def update_priorities(self, indices: np.ndarray, td_errors: np.ndarray) -> None:
        indices = np.asarray(indices, dtype=np.int64)
        if len(indices) != len(td_errors):
            raise ReplayError(f"{len(indices)} indices but {len(td_errors)} TD errors")
        live = self.storage.is_transition[indices]  # a slot may have been evicted since sampling
        priorities = self.priorities_from_td(indices[live], np.asarray(td_errors)[live])
        if len(priorities):
            self._set(indices[live], priorities)
            self.max_priority = max(self.max_priority, float(priorities.max()))

    def _select(self, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        total = self.sums.root
        edges = np.arange(batch_size, dtype=np.float64) * (total / batch_size)
        values = edges + self.rng.random(batch_size) * (total / batch_size)
        slots = self.sums.find(np.minimum(values, np.nextafter(total, 0.0)))
        beta = self.beta
        self.samples += 1
        n = len(self)
        probabilities = self.sums.get(slots) / total
        max_weight = (n * self.mins.root / total) ** -beta
        weights = (n * probabilities) ** -beta / max_weight
        return slots, weights.astype(np.float32)

    def nbytes(self) -> int:
        return super().nbytes() + self.sums.tree.nbytes + self.mins.tree.nbytes

    def state_dict(self) -> dict[str, Any]:
        state = super().state_dict()
        state.update(
            leaves=self.sums.get(np.arange(self.storage.capacity)),
            max_priority=self.max_priority,
            samples=self.samples,
        )
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        leaves = np.asarray(state["leaves"])
        slots = np.arange(len(leaves))
        self.sums.set(slots, leaves)
        self.mins.set(slots, np.where(leaves > 0, leaves, np.inf))
        self.max_priority = float(state["max_priority"])
        self.samples = int(state["samples"])
