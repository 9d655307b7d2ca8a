"""Small statistics for experiment tables: bootstrap confidence intervals, permutation tests.

Only numpy: percentile bootstrap for a mean (Efron & Tibshirani 1993, ch. 13) and a two-sided
permutation test on the difference of two means, both seeded so a report regenerates to the
same numbers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

RESAMPLES = 10_000


@dataclass(frozen=True)
class Estimate:
    """A mean with a 95% bootstrap confidence interval over ``n`` finite values."""

    mean: float
    low: float
    high: float
    n: int

    def __str__(self) -> str:
        if self.n == 0:
            return "n/a"
        if self.n == 1:
            return f"{self.mean:.3g} (n=1)"
        return f"{self.mean:.3g} [{self.low:.3g}, {self.high:.3g}]"


def mean_ci(values: Sequence[float], seed: int = 0, level: float = 0.95) -> Estimate:
    """Mean of the finite values and its percentile-bootstrap confidence interval."""
    data = np.asarray([v for v in values if np.isfinite(v)], dtype=float)
    if data.size == 0:
        return Estimate(float("nan"), float("nan"), float("nan"), 0)
    if data.size == 1:
        return Estimate(float(data[0]), float(data[0]), float(data[0]), 1)
    rng = np.random.default_rng(seed)
    means = data[rng.integers(0, data.size, size=(RESAMPLES, data.size))].mean(axis=1)
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(means, [tail, 1.0 - tail])
    return Estimate(float(data.mean()), float(low), float(high), int(data.size))


def permutation_p_value(a: Sequence[float], b: Sequence[float], seed: int = 0) -> float:
    """Two-sided p-value of mean(a) != mean(b) by random relabelling (finite values only)."""
    x = np.asarray([v for v in a if np.isfinite(v)], dtype=float)
    y = np.asarray([v for v in b if np.isfinite(v)], dtype=float)
    if x.size == 0 or y.size == 0:
        return float("nan")
    observed = abs(x.mean() - y.mean())
    pooled = np.concatenate([x, y])
    rng = np.random.default_rng(seed)
    permuted = np.array([rng.permutation(pooled) for _ in range(RESAMPLES)])
    differences = np.abs(permuted[:, : x.size].mean(axis=1) - permuted[:, x.size :].mean(axis=1))
    return float((np.count_nonzero(differences >= observed - 1e-12) + 1) / (RESAMPLES + 1))


def holm_adjusted(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (Holm 1979, Scand. J. Statist. 6:65-70), in the input order.

    Sort the m p-values ascending; the k-th smallest (k from 0) is multiplied by m - k, the running
    maximum keeps the adjusted values monotone, and each is capped at 1. Rejecting where the
    adjusted value is below alpha controls the family-wise error rate at alpha across the claims,
    which testing each at alpha does not. NaN (a claim not tested) stays NaN and does not count
    towards m.
    """
    finite = [(p, i) for i, p in enumerate(p_values) if np.isfinite(p)]
    adjusted = [float("nan")] * len(p_values)
    running = 0.0
    for k, (p, i) in enumerate(sorted(finite)):
        running = max(running, min(1.0, (len(finite) - k) * p))
        adjusted[i] = running
    return adjusted
