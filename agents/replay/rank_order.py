"""An approximate order of slots by score, kept with vectorised numpy only.

Rank-based prioritisation needs each transition's rank, but a full sort of 10^6 scores costs
~0.1 s, far too much per update, and a binary heap (Schaul et al. 2016, B.2.1) needs a Python
loop of sifts per sampled transition. Here the order is three segments, read as one ranking:

1. *fresh*: transitions stored since the last re-sort and not yet replayed (rank 1, 2, ...: a
   new transition is replayed soon, as Schaul et al. insert it at maximal priority);
2. *sorted*: every transition ordered by score at the last re-sort, best first;
3. *pending*: transitions replayed since the last re-sort, whose new score is not yet placed
   (lowest ranks until then: they were just replayed).

A re-sort (every K updates: one ``argsort``) merges all three by their current scores. A slot
that is evicted, or evicted and reused, leaves a stale entry behind in its old segment; each
slot records the segment that holds its live entry (:attr:`segment`), and sampling redraws
positions that hit a stale entry; when stale entries make the ranking longer than the
capacity, they are dropped (:meth:`RankOrder.compact`). Between re-sorts the order is approximate, exactly as the
heap's is; after a re-sort it is exact.
"""

from __future__ import annotations

from typing import Any

import numpy as np

NONE, FRESH, SORTED, PENDING = 0, 1, 2, 3


class RankOrder:
    """Fresh / sorted / pending segments over slots ``0 .. capacity - 1``.

    :param capacity: largest slot number + 1.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.segment = np.zeros(capacity, dtype=np.int8)
        """Which segment holds each slot's live entry (NONE, FRESH, SORTED or PENDING)."""
        self.fresh = np.zeros(0, dtype=np.int64)
        self.sorted = np.zeros(0, dtype=np.int64)
        self.pending = np.zeros(0, dtype=np.int64)

    def __len__(self) -> int:
        """Entries in the ranking, stale ones included (they are redrawn when sampled)."""
        return len(self.fresh) + len(self.sorted) + len(self.pending)

    def live(self) -> int:
        """Slots in the ranking."""
        return int(np.count_nonzero(self.segment))

    def admit(self, slot: int) -> None:
        """A new transition at ``slot``: the newest fresh entry."""
        self.fresh = np.append(self.fresh, slot)
        self.segment[slot] = FRESH

    def remove(self, slot: int) -> None:
        """The transition at ``slot`` was evicted (its entry goes stale)."""
        self.segment[slot] = NONE

    def replayed(self, slots: np.ndarray) -> None:
        """Slots that were replayed and got new scores move to the pending segment."""
        codes = self.segment[slots]
        slots = np.sort(slots[(codes != NONE) & (codes != PENDING)])
        if len(slots):  # np.unique's result, 5x faster at 256 slots
            slots = slots[np.concatenate(([True], slots[1:] != slots[:-1]))]
        self.segment[slots] = PENDING
        self.fresh = self.fresh[self.segment[self.fresh] == FRESH]
        self.pending = np.concatenate([self.pending, slots])

    def resort(self, slots: np.ndarray, keys: np.ndarray) -> None:
        """Make ``slots`` (every live slot) the sorted segment by ``keys``, highest first
        (ties: lower slot first), and empty the other two."""
        order = descending_order(np.asarray(slots), keys)
        self.sorted = np.asarray(slots, dtype=np.int64)[order]
        self.fresh = np.zeros(0, dtype=np.int64)
        self.pending = np.zeros(0, dtype=np.int64)
        self.segment[:] = NONE
        self.segment[self.sorted] = SORTED

    def compact(self) -> None:
        """Drop the stale entries, keeping the order of the live ones (len becomes :meth:`live`)."""
        self.fresh = self.fresh[self.segment[self.fresh] == FRESH]
        self.sorted = self.sorted[self.segment[self.sorted] == SORTED]
        self.pending = self.pending[self.segment[self.pending] == PENDING]

    def at(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Slots at ranking positions (0 = rank 1) and whether each entry is live."""
        n_fresh, n_sorted = len(self.fresh), len(self.sorted)
        slots = np.empty(len(positions), dtype=np.int64)
        codes = np.empty(len(positions), dtype=np.int8)
        for segment, array, start in (
            (FRESH, self.fresh, 0),
            (SORTED, self.sorted, n_fresh),
            (PENDING, self.pending, n_fresh + n_sorted),
        ):
            inside = (positions >= start) & (positions < start + len(array))
            slots[inside] = array[positions[inside] - start]
            codes[inside] = segment
        return slots, self.segment[slots] == codes

    def ranks(self, slots: np.ndarray) -> np.ndarray:
        """Ranking position of each live slot (for tests; O(len))."""
        order = np.concatenate([self.fresh, self.sorted, self.pending])
        codes = np.concatenate(
            [np.full(len(self.fresh), FRESH), np.full(len(self.sorted), SORTED), np.full(len(self.pending), PENDING)]
        )
        live = self.segment[order] == codes
        position = np.full(self.capacity, -1, dtype=np.int64)
        position[order[live]] = np.flatnonzero(live)
        return position[slots]

    def state(self) -> dict[str, Any]:
        return {
            "segment": self.segment.copy(),
            "fresh": self.fresh.copy(),
            "sorted": self.sorted.copy(),
            "pending": self.pending.copy(),
        }

    def load(self, state: dict[str, Any]) -> None:
        self.segment[:] = state["segment"]
        self.fresh = np.asarray(state["fresh"], dtype=np.int64).copy()
        self.sorted = np.asarray(state["sorted"], dtype=np.int64).copy()
        self.pending = np.asarray(state["pending"], dtype=np.int64).copy()


def descending_order(slots: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """The permutation ordering ``keys`` highest first, equal keys by lower slot first.

    What ``np.lexsort((slots, -keys))`` gives, 2.6x faster at 2e5 entries (39 -> 15 ms; a re-sort per
    ``resort_every`` updates was a fifth of RPER's sampling cost): an unstable quicksort of the
    keys, then only the runs of equal keys (never-replayed transitions all score +inf) are put
    in slot order.
    """
    order = np.argsort(-keys)
    ranked = keys[order]
    tied = np.flatnonzero(ranked[1:] == ranked[:-1])
    if len(tied):
        members = np.unique(np.concatenate([tied, tied + 1]))  # positions inside runs of equal keys
        order[members] = order[members[np.lexsort((slots[order[members]], -ranked[members]))]]
    return order
