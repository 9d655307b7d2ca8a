"""The paper's robustness-prioritised replay (RPER), in its coherent and its printed reading.

Each stored transition i gets the score s_i = k1 |delta_i| + k2 R_i + k3 rho_i (paper eq. 10,
:class:`~agents.replay.robustness_score.RobustnessScore`). The paper then writes p_i = 1/rank(i)
with rank(i) equal to that score. Two readings:

- ``priority = "rank"`` (default, coherent): rank(i) is the position of i when transitions are
  ordered by score, highest first (rank 1 = best), p_i = 1/rank(i), P(i) = p_i^alpha / sum_k p_k^alpha
  -- Schaul et al.'s rank-based prioritisation with the paper's score as the key. This is what
  the text means ("experiences with higher robustness ... should be given a higher priority").
  :class:`RankPrioritizedReplay`.
- ``priority = "inverse-score"`` (printed): p_i = 1 / s_i literally, sampled proportionally.
  It inverts the intent (a higher score gets a lower priority) and is undefined for s_i <= 0,
  where we floor s_i at ``score_floor``. :class:`InverseScoreReplay`.

The TD errors of sampled transitions are stored after every update; the score statistics and
(rank reading) the full order are recomputed every ``resort_every`` updates.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pomsrl.agents.errors import ReplayError
from pomsrl.agents.replay.base import ReplayBuffer
from pomsrl.agents.replay.prioritized import PrioritizedReplay, annealed_beta
from pomsrl.agents.replay.rank_order import RankOrder
from pomsrl.agents.replay.robustness_score import RobustnessScore
from pomsrl.agents.replay.storage import TransitionStorage

PRIORITY_READINGS = ("rank", "inverse-score")

REDRAW_TRIES = 8
"""Candidates drawn at once for each sample that hit a stale entry (see ``RankPrioritizedReplay._select``)."""


class _ScoredTransitions:
    """Per-slot |delta| (inf until first replayed) and the score function, shared by both readings."""

    def __init__(self, storage: TransitionStorage, score: RobustnessScore, resort_every: int) -> None:
        if resort_every < 1:
            raise ReplayError(f"resort_every must be >= 1 update, got {resort_every}")
        self.storage = storage
        self.score = score
        self.resort_every = resort_every
        self.td_abs = np.full(storage.capacity, np.inf)
        self.updates = 0

    def scores(self, slots: np.ndarray) -> np.ndarray:
        storage = self.storage
        return self.score(self.td_abs[slots], storage.rewards[slots], storage.rho[slots])

    def record(self, slots: np.ndarray, td_errors: np.ndarray) -> bool:
        """Store new |delta|; returns True when a periodic refresh is due."""
        self.td_abs[slots] = np.abs(td_errors)
        self.updates += 1
        return self.updates % self.resort_every == 0

    def refresh_statistics(self) -> np.ndarray:
        """Recompute the score statistics over the stored transitions; returns the valid slots."""
        valid = self.storage.valid_slots()
        self.score.refresh(self.td_abs[valid], self.storage.rewards[valid], self.storage.rho[valid])
        return valid

    def state(self) -> dict[str, Any]:
        return {"td_abs": self.td_abs.copy(), "updates": self.updates, "score": self.score.state()}

    def load(self, state: dict[str, Any]) -> None:
        self.td_abs[:] = state["td_abs"]
        self.updates = int(state["updates"])
        self.score.load(state["score"])


class RankPrioritizedReplay(ReplayBuffer):
    """RPER, rank reading: P(i) ∝ (1/rank(i))^alpha over an approximately sorted order.

    The order (:class:`~pomsrl.agents.replay.rank_order.RankOrder`) is kept with vectorised
    numpy: new transitions rank first until replayed, replayed ones wait at the end until the
    re-sort every ``resort_every`` updates places them by their new score. Sampling inverts the
    rank distribution exactly: the cumulative table of k^-alpha for k = 1..capacity is
    computed once, so one minibatch is B stratified draws plus a binary search each (Schaul et
    al. precompute equal-probability rank segments and draw uniformly inside each; inverting
    the table is as cheap and exact). A draw that hits a stale entry is redrawn.
    IS weights w_i = (n P(i))^-beta / max_j w_j, the max at rank n.
    """

    def __init__(
        self,
        storage: TransitionStorage,
        seed: int,
        score: RobustnessScore,
        alpha: float = 0.7,
        beta0: float = 0.5,
        beta_steps: int = 100_000,
        resort_every: int = 100,
    ) -> None:
        super().__init__(storage, seed)
        if alpha < 0 or not 0 <= beta0 <= 1:
            raise ReplayError(f"RPER needs alpha >= 0 and 0 <= beta0 <= 1; got alpha={alpha}, beta0={beta0}")
        self.alpha, self.beta0, self.beta_steps = alpha, beta0, beta_steps
        self.scored = _ScoredTransitions(storage, score, resort_every)
        self.order = RankOrder(storage.capacity)
        self.rank_cdf = np.cumsum(np.arange(1, storage.capacity + 1, dtype=np.float64) ** -alpha)
        self.samples = 0

    @property
    def beta(self) -> float:
        return annealed_beta(self.beta0, self.samples, self.beta_steps)

    def _admit(self, slot: int) -> None:
        self.scored.td_abs[slot] = np.inf
        self.order.admit(slot)

    def _forget(self, slot: int) -> None:
        self.order.remove(slot)

    def update_priorities(self, indices: np.ndarray, td_errors: np.ndarray) -> None:
        indices = np.asarray(indices, dtype=np.int64)
        if len(indices) != len(td_errors):
            raise ReplayError(f"{len(indices)} indices but {len(td_errors)} TD errors")
        live = self.storage.is_transition[indices]
        indices = indices[live]
        due = self.scored.record(indices, np.asarray(td_errors)[live])
        self.order.replayed(indices)
        if due:
            self.resort()

    def resort(self) -> None:
        """Refresh the score statistics and sort the whole order exactly (every K updates)."""
        valid = self.scored.refresh_statistics()
        self.order.resort(valid, self.scored.scores(valid))

    def probabilities(self, positions: np.ndarray) -> np.ndarray:
        """P of ranking positions (rank = position + 1) over the current ranking."""
        n = len(self.order)
        return (positions + 1.0) ** -self.alpha / self.rank_cdf[n - 1]

    def _select(self, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        if len(self.order) > self.storage.capacity:  # stale entries piled up: the table covers capacity ranks
            self.order.compact()
        n = len(self.order)
        if n > len(self.rank_cdf):
            self._extend_rank_table(n)
        cdf = self.rank_cdf[:n]
        total = cdf[-1]
        values = (np.arange(batch_size) + self.rng.random(batch_size)) * (total / batch_size)
        positions = np.minimum(np.searchsorted(cdf, values, side="right"), n - 1)
        slots, live = self.order.at(positions)
        while not live.all():  # stale entries (replayed or evicted slots): redraw those only
            redraw = np.flatnonzero(~live)
            # Rejection sampling, REDRAW_TRIES candidates per stale draw in one call: the first live
            # one is what drawing one by one would give. Stale entries hold much of the top ranks'
            # mass between re-sorts, so one candidate per round took ~10 rounds of calls.
            values = self.rng.random((len(redraw), REDRAW_TRIES)) * total
            candidates = np.minimum(np.searchsorted(cdf, values, side="right"), n - 1)
            found_slots, found_live = (a.reshape(candidates.shape) for a in self.order.at(candidates.ravel()))
            hit = found_live.any(axis=1)
            first = found_live.argmax(axis=1)[hit]
            redraw = redraw[hit]
            positions[redraw] = candidates[hit, first]
            slots[redraw] = found_slots[hit, first]
            live[redraw] = True
        beta = self.beta
        self.samples += 1
        probabilities = self.probabilities(positions)
        max_weight = (n * self.probabilities(np.array([n - 1]))[0]) ** -beta
        weights = (n * probabilities) ** -beta / max_weight
        return slots, weights.astype(np.float32)

    def _extend_rank_table(self, n: int) -> None:
        """Continue the table of sum_k k^-alpha to at least n ranks (its entries so far unchanged).

        A compacted ranking can still be longer than the capacity: a slot that is replayed,
        evicted, stored again and replayed again before the next re-sort has two live pending
        entries (both count as ranks until the re-sort), and a ring with fewer free slots than
        such duplicates failed here with an IndexError. The table now grows instead; a ranking
        that fits the capacity samples exactly as before.
        """
        start = len(self.rank_cdf)
        end = max(n, start + start // 8)
        terms = np.arange(start + 1, end + 1, dtype=np.float64) ** -self.alpha
        tail = np.cumsum(np.concatenate([self.rank_cdf[-1:], terms]))[1:]  # the running sum, continued
        self.rank_cdf = np.concatenate([self.rank_cdf, tail])

    def nbytes(self) -> int:
        return super().nbytes() + self.scored.td_abs.nbytes + self.rank_cdf.nbytes + self.order.nbytes()

    def state_dict(self) -> dict[str, Any]:
        state = super().state_dict()
        state.update(scored=self.scored.state(), order=self.order.state(), samples=self.samples)
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.scored.load(state["scored"])
        self.order.load(state["order"])  # as saved: a resumed run samples as an uninterrupted one
        self.samples = int(state["samples"])


class InverseScoreReplay(PrioritizedReplay):
    """RPER, printed reading: proportional replay with p_i = 1 / max(s_i, score_floor)."""

    def __init__(
        self,
        storage: TransitionStorage,
        seed: int,
        score: RobustnessScore,
        alpha: float = 0.7,
        beta0: float = 0.5,
        beta_steps: int = 100_000,
        resort_every: int = 1000,
        score_floor: float = 1e-3,
    ) -> None:
        super().__init__(storage, seed, alpha=alpha, beta0=beta0, beta_steps=beta_steps)
        if score_floor <= 0:
            raise ReplayError(f"score_floor must be > 0, got {score_floor}")
        self.score_floor = score_floor
        self.scored = _ScoredTransitions(storage, score, resort_every)

    def priorities_from_td(self, indices: np.ndarray, td_errors: np.ndarray) -> np.ndarray:
        if self.scored.record(indices, td_errors):
            self.scored.refresh_statistics()
        return 1.0 / np.maximum(self.scored.scores(indices), self.score_floor)

    def state_dict(self) -> dict[str, Any]:
        state = super().state_dict()
        state["scored"] = self.scored.state()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.scored.load(state["scored"])
