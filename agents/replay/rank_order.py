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

FILTER_BELOW = 1 << 14
"""Sorted segments up to this length are compacted by a plain filter (faster there than hiding positions)."""


class RankOrder:
    """Fresh / sorted / pending segments over slots ``0 .. capacity - 1``.

    :param capacity: largest slot number + 1.

    Costs: an add and an eviction O(1) (amortised); an update O(B), plus O(fresh) when a fresh
    entry was replayed or evicted; a compaction O(fresh + pending + stale entries), not
    O(capacity). Above :data:`FILTER_BELOW` entries the sorted segment is kept as the last
    re-sort left it: a compaction only hides the positions of its stale entries
    (:attr:`_hidden`), and the ranking reads around them, entry for entry the ranking the filter
    of every entry would leave. That filter cost 1.5 ms at 10^6 entries and 0.1 ms at 10^5, and
    a full ring compacts every one to three updates (a sixth of RPER's time per update in the
    shipped layout at 2e5); hiding costs 0.1 ms at 10^6 and 0.03 ms at 10^5.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.segment = np.zeros(capacity, dtype=np.int8)
        """Which segment holds each slot's live entry (NONE, FRESH, SORTED or PENDING)."""
        # fresh and pending grow at their end, one slot per add and a batch per update: each is
        # a buffer with spare room (doubled when full) and a length, so an append costs O(1)
        # amortised. np.append copied the whole segment: filling 10^6 slots with no update in
        # between (a long warm-up; the benchmark) cost 85 us per add on average, now 2 us.
        self._fresh = _GrowingSlots()
        self._pending = _GrowingSlots()
        self._sorted = np.zeros(0, dtype=np.int64)
        """The sorted segment as the last re-sort left it, hidden (compacted) entries included."""
        self._place = np.zeros(capacity, dtype=np.int32 if capacity < 2**31 else np.int64)
        """Index of each slot in :attr:`_sorted` (valid for the slots in it once :attr:`_placed`)."""
        self._placed = False
        self._hidden = np.zeros(0, dtype=np.int64)
        """Indices into :attr:`_sorted` removed by compactions, ascending."""
        self._shift = np.zeros(0, dtype=np.int64)
        """``_hidden[i] - i``: entries of the ranking's sorted segment before each hidden one."""
        self._left = _GrowingSlots()
        """Slots that left the sorted segment (replayed or evicted) since the last compaction: its stale entries."""
        self._stale_fresh = self._stale_pending = False
        """Whether an entry of fresh / pending may have gone stale since that segment was last filtered."""

    @property
    def fresh(self) -> np.ndarray:
        """Fresh entries, oldest (rank 1) first: a view, valid until the next change of the order."""
        return self._fresh.view()

    @property
    def sorted(self) -> np.ndarray:
        """Sorted entries, best first (stale ones not yet compacted included), as one array."""
        if len(self._hidden):
            return np.delete(self._sorted, self._hidden)
        return self._sorted

    @property
    def pending(self) -> np.ndarray:
        """Pending entries in the order they were replayed: a view, as :attr:`fresh`."""
        return self._pending.view()

    def _sorted_length(self) -> int:
        return len(self._sorted) - len(self._hidden)

    def __len__(self) -> int:
        """Entries in the ranking, stale ones included (they are redrawn when sampled)."""
        return self._fresh.n + self._sorted_length() + self._pending.n

    def live(self) -> int:
        """Slots in the ranking."""
        return int(np.count_nonzero(self.segment))

    def admit(self, slot: int) -> None:
        """A new transition at ``slot``: the newest fresh entry (an entry the slot still had goes stale)."""
        code = self.segment[slot]  # not NONE where the storage reuses a slot at an episode start without an eviction
        if code == SORTED:
            self._left.append(slot)
        elif code == PENDING:
            self._stale_pending = True
        self._fresh.append(slot)
        self.segment[slot] = FRESH

    def remove(self, slot: int) -> None:
        """The transition at ``slot`` was evicted (its entry goes stale)."""
        code = self.segment[slot]
        if code == SORTED:
            self._left.append(slot)
        elif code == FRESH:
            self._stale_fresh = True
        elif code == PENDING:
            self._stale_pending = True
        self.segment[slot] = NONE

    def replayed(self, slots: np.ndarray) -> None:
        """Slots that were replayed and got new scores move to the pending segment."""
        codes = self.segment[slots]
        slots = np.sort(slots[(codes != NONE) & (codes != PENDING)])
        if len(slots):  # np.unique's result, 5x faster at 256 slots
            slots = slots[np.concatenate(([True], slots[1:] != slots[:-1]))]
        codes = self.segment[slots]
        self._left.extend(slots[codes == SORTED])
        self.segment[slots] = PENDING
        if self._stale_fresh or (codes == FRESH).any():
            self._filter_fresh()
        self._pending.extend(slots)

    def _filter_fresh(self) -> None:
        self._fresh.keep(self.segment[self.fresh] == FRESH)
        self._stale_fresh = False

    def resort(self, slots: np.ndarray, keys: np.ndarray) -> None:
        """Make ``slots`` (every live slot) the sorted segment by ``keys``, highest first
        (ties: lower slot first), and empty the other two."""
        order = descending_order(np.asarray(slots), keys)
        self._set_sorted(np.asarray(slots, dtype=np.int64)[order])
        self._fresh.clear()
        self._pending.clear()
        self.segment[:] = NONE
        self.segment[self._sorted] = SORTED
        self._left.clear()
        self._stale_fresh = self._stale_pending = False

    def _set_sorted(self, slots: np.ndarray) -> None:
        self._sorted = slots
        self._placed = False  # filled at the first compaction (none while the buffer is filling)
        self._hidden = self._shift = np.zeros(0, dtype=np.int64)

    def compact(self) -> None:
        """Drop the stale entries, keeping the order of the live ones (len becomes :meth:`live`)."""
        if self._stale_fresh:
            self._filter_fresh()
        if self._left.n and len(self._sorted) <= FILTER_BELOW:
            self._set_sorted(self._sorted[self.segment[self._sorted] == SORTED])
            self._left.clear()
        elif self._left.n:
            if not self._placed:
                self._place[self._sorted] = np.arange(len(self._sorted), dtype=self._place.dtype)
                self._placed = True
            gone = np.sort(self._place[self._left.view()]).astype(np.int64)
            self._hidden = _merge(self._hidden, gone)
            self._shift = self._hidden - np.arange(len(self._hidden))
            self._left.clear()
        if self._stale_pending:
            self._pending.keep(self.segment[self.pending] == PENDING)
            self._stale_pending = False

    def at(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Slots at ranking positions (0 = rank 1) and whether each entry is live."""
        n_fresh, n_sorted = self._fresh.n, self._sorted_length()
        # Each segment's candidate at every position (clipped where outside it), then one choice:
        # no boolean masks or partial assignments (half the numpy calls of a pass per segment).
        slots = self._fresh.data.take(positions, mode="clip")
        codes = np.full(len(positions), FRESH, dtype=np.int8)
        beyond = positions >= n_fresh
        if n_sorted:
            places = positions - n_fresh
            if len(self._shift):  # step over the hidden entries before each place
                places += self._shift.searchsorted(places, side="right")
            np.copyto(slots, self._sorted.take(places, mode="clip"), where=beyond)
            codes[beyond] = SORTED
        last = positions >= n_fresh + n_sorted
        if self._pending.n:
            np.copyto(slots, self._pending.data.take(positions - (n_fresh + n_sorted), mode="clip"), where=last)
        codes[last] = PENDING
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

    def nbytes(self) -> int:
        """Bytes held by the order's arrays (the spare room of the growing segments included)."""
        arrays = (self.segment, self._sorted, self._place, self._hidden, self._shift)
        return sum(a.nbytes for a in arrays) + sum(g.data.nbytes for g in (self._fresh, self._pending, self._left))

    def state(self) -> dict[str, Any]:
        return {
            "segment": self.segment.copy(),
            "fresh": self.fresh.copy(),
            "sorted": self.sorted.copy(),
            "pending": self.pending.copy(),
        }

    def load(self, state: dict[str, Any]) -> None:
        self.segment[:] = state["segment"]
        self._fresh.clear()
        self._fresh.extend(np.asarray(state["fresh"], dtype=np.int64))
        self._set_sorted(np.asarray(state["sorted"], dtype=np.int64).copy())
        self._left.clear()
        self._left.extend(self._sorted[self.segment[self._sorted] != SORTED])  # its stale entries
        self._pending.clear()
        self._pending.extend(np.asarray(state["pending"], dtype=np.int64))
        self._stale_fresh = self._stale_pending = True


def _merge(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The union of two ascending arrays with no common element, ascending (O(len), unlike a sort)."""
    merged = np.empty(len(a) + len(b), dtype=np.int64)
    at_b = a.searchsorted(b) + np.arange(len(b))
    others = np.ones(len(merged), dtype=bool)
    others[at_b] = False
    merged[at_b] = b
    merged[others] = a
    return merged


class _GrowingSlots:
    """An int64 array that grows at its end in amortised O(1): spare room, doubled when full."""

    def __init__(self) -> None:
        self.data = np.zeros(64, dtype=np.int64)
        self.n = 0

    def view(self) -> np.ndarray:
        return self.data[: self.n]

    def _room(self, needed: int) -> None:
        if needed > len(self.data):
            data = np.zeros(max(needed, 2 * len(self.data)), dtype=np.int64)
            data[: self.n] = self.data[: self.n]
            self.data = data

    def append(self, slot: int) -> None:
        if self.n == len(self.data):
            self._room(self.n + 1)
        self.data[self.n] = slot
        self.n += 1

    def extend(self, slots: np.ndarray) -> None:
        end = self.n + len(slots)
        self._room(end)
        self.data[self.n : end] = slots
        self.n = end

    def keep(self, mask: np.ndarray) -> None:
        """Keep the entries where ``mask`` (one per entry) is True, in their order."""
        kept = self.data[: self.n][mask]
        self.data[: len(kept)] = kept
        self.n = len(kept)

    def clear(self) -> None:
        """Empty it; room for more than 2^16 entries (a long warm-up's fresh segment) is given back."""
        self.n = 0
        if len(self.data) > 1 << 16:
            self.data = np.zeros(64, dtype=np.int64)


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
