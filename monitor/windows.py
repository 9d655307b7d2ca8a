"""Vectorised sliding-window max/min for the offline evaluator.

``sliding(x, w, np.maximum)[t] = max(x[max(0, t-w+1) : t+1])``, the window truncated at the
start of the trace, in O(n) whatever ``w`` (van Herk 1992; Gil & Werman 1993): split the
padded signal into blocks of ``w``, take running maxima forward and backward inside each
block, and combine one value of each. Maxima only select elements, so the result is
bitwise one of the inputs, as in the online deque.
"""

from __future__ import annotations

import numpy as np


def sliding(x: np.ndarray, width: int, reduce: np.ufunc) -> np.ndarray:
    """Running ``reduce`` (``np.maximum`` or ``np.minimum``) over the last ``width`` samples."""
    n = len(x)
    if width >= n:
        return reduce.accumulate(x) if n else x.copy()
    if width == 1:
        return x.copy()
    empty = -np.inf if reduce is np.maximum else np.inf
    # Pad in front so that every window is full, and at the back to a whole number of blocks.
    total = n + width - 1
    blocks = -(-total // width)
    padded = np.full(blocks * width, empty)
    padded[width - 1 : width - 1 + n] = x
    grid = padded.reshape(blocks, width)
    forward = reduce.accumulate(grid, axis=1).ravel()
    backward = reduce.accumulate(grid[:, ::-1], axis=1)[:, ::-1].ravel()
    # Window ending at padded index j = t + width - 1 starts at t: backward[t] covers t..end of
    # its block, forward[j] covers the start of j's block..j.
    return reduce(backward[:n], forward[width - 1 : width - 1 + n])


def delay(x: np.ndarray, steps: int, fill: float) -> np.ndarray:
    """``x`` shifted ``steps`` samples later, the first ``steps`` samples set to ``fill``."""
    if steps == 0:
        return x
    out = np.full(len(x), fill)
    out[steps:] = x[: len(x) - steps] if steps < len(x) else x[:0]
    return out
