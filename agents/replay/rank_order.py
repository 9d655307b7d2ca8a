"""An approximately sorted order of slots by score: a binary max-heap (Schaul et al. 2016, B.2.1).

Rank-based prioritisation needs each transition's rank, but sorting 10^6 scores per update
costs ~0.1 s. Schaul et al. keep the scores in a binary heap, whose array is approximately
sorted (a parent is never below its children and the top is the exact maximum), take the heap
position as the rank, and fully re-sort every so often. Updating one score is a sift in
O(log n); the re-sort is one numpy argsort, and a sorted array is a valid heap.

Keys and slots live in preallocated ``array.array`` buffers: element access from Python is
fast, storage is 8 bytes per entry, and numpy views the same memory for the vectorised parts.
"""

from __future__ import annotations

from array import array

import numpy as np

from pomsrl.agents.errors import ReplayError


class RankOrder:
    """Max-heap of (score, slot) with a slot -> position index.

    :param capacity: largest slot number + 1 (and largest heap size).
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._keys = array("d", bytes(8 * capacity))
        self._slots = array("q", bytes(8 * capacity))
        self._where = array("q", [-1]) * capacity
        self.n = 0

    def __len__(self) -> int:
        return self.n

    def __contains__(self, slot: int) -> bool:
        return self._where[slot] >= 0

    def keys(self) -> np.ndarray:
        """Scores in heap order (a read-only view, position 0 = rank 1)."""
        view = np.frombuffer(self._keys, dtype=np.float64)[: self.n]
        view.flags.writeable = False
        return view

    def slots(self) -> np.ndarray:
        """Slots in heap order (a read-only view)."""
        view = np.frombuffer(self._slots, dtype=np.int64)[: self.n]
        view.flags.writeable = False
        return view

    def positions(self, slots: np.ndarray) -> np.ndarray:
        """Heap positions (approximate rank - 1) of slots; -1 where absent."""
        return np.frombuffer(self._where, dtype=np.int64)[np.asarray(slots, dtype=np.int64)]

    def set(self, slot: int, key: float) -> None:
        """Insert ``slot`` with ``key`` or change its key, restoring the heap property."""
        position = self._where[slot]
        if position < 0:
            position = self.n
            self.n += 1
            self._slots[position] = slot
            self._where[slot] = position
            self._keys[position] = key
            self._sift_up(position)
            return
        old = self._keys[position]
        self._keys[position] = key
        if key > old:
            self._sift_up(position)
        elif key < old:
            self._sift_down(position)

    def remove(self, slot: int) -> None:
        """Drop ``slot`` (its transition was evicted)."""
        position = self._where[slot]
        if position < 0:
            raise ReplayError(f"slot {slot} is not in the rank order")
        last = self.n - 1
        self._where[slot] = -1
        self.n = last
        if position == last:
            return
        moved_key, moved_slot = self._keys[last], self._slots[last]
        self._keys[position], self._slots[position] = moved_key, moved_slot
        self._where[moved_slot] = position
        self._sift_up(position)
        self._sift_down(self._where[moved_slot])

    def resort(self, slots: np.ndarray, keys: np.ndarray) -> None:
        """Replace the whole order by ``slots`` sorted by ``keys``, descending (ties: lower slot first)."""
        order = np.lexsort((slots, -keys))
        self.load(keys[order], slots[order])

    def load(self, keys: np.ndarray, slots: np.ndarray) -> None:
        """Take ``keys``/``slots`` as the heap array as is (a sorted or saved heap array)."""
        n = len(slots)
        np.frombuffer(self._keys, dtype=np.float64)[:n] = keys
        np.frombuffer(self._slots, dtype=np.int64)[:n] = slots
        where = np.frombuffer(self._where, dtype=np.int64)
        where[:] = -1
        where[slots] = np.arange(n)
        self.n = n

    def _sift_up(self, position: int) -> None:
        keys, slots, where = self._keys, self._slots, self._where
        key, slot = keys[position], slots[position]
        while position > 0:
            parent = (position - 1) >> 1
            if keys[parent] >= key:
                break
            keys[position], slots[position] = keys[parent], slots[parent]
            where[slots[position]] = position
            position = parent
        keys[position], slots[position] = key, slot
        where[slot] = position

    def _sift_down(self, position: int) -> None:
        keys, slots, where, n = self._keys, self._slots, self._where, self.n
        key, slot = keys[position], slots[position]
        while True:
            child = 2 * position + 1
            if child >= n:
                break
            if child + 1 < n and keys[child + 1] > keys[child]:
                child += 1
            if keys[child] <= key:
                break
            keys[position], slots[position] = keys[child], slots[child]
            where[slots[position]] = position
            position = child
        keys[position], slots[position] = key, slot
        where[slot] = position

    def is_heap(self) -> bool:
        """Heap property and index consistency (for tests)."""
        keys = self.keys()
        children = np.arange(1, self.n)
        ordered = bool(np.all(keys[(children - 1) // 2] >= keys[children]))
        consistent = bool(np.all(self.positions(self.slots()) == np.arange(self.n)))
        return ordered and consistent
