"""The paper's experience score: k1 |delta| + k2 R + k3 rho (its equation 10), on comparable scales.

The three terms come in different units: |delta| in return units (up to the crash penalty),
the reward per step, and robustness in the units of the spec (metres for the car-following
spec). With the raw terms and unit weights the largest term decides alone, so k1:k2:k3 would
not mean what the paper says. Two normalisations:

- ``"zscore"`` (default, coherent): each term enters as its z-score over the stored
  transitions, ``(x - mean) / std``, so every term has unit spread and the weights are the
  relative importance of TD error, reward and robustness. For the reward this is the paper's
  equation 9 read as "mapped to the range of a standard normal distribution"; it keeps the
  sign, so good rewards and high robustness score high.
- ``"printed"``: the printed form, kept to reproduce the paper literally: |delta| and rho raw,
  R_i = sqrt((r_i - mean)^2 / sigma) with sigma the standard deviation (it discards the sign
  and mixes units).

The statistics are taken over all stored transitions at each refresh (every K updates,
together with the re-sort) and held fixed in between; a never-replayed transition scores +inf.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pomsrl.agents.errors import ReplayError

SCORE_NORMS = ("zscore", "printed")


def _moments(values: np.ndarray) -> tuple[float, float]:
    if not len(values):
        return 0.0, 1.0
    return float(np.mean(values, dtype=np.float64)), max(float(np.std(values, dtype=np.float64)), 1e-8)


@dataclass
class RobustnessScore:
    """Score function of the RPER buffer and its statistics (mean, std per term)."""

    k1: float = 1.0
    k2: float = 1.0
    k3: float = 1.0
    norm: str = "zscore"
    stats: dict[str, tuple[float, float]] = field(
        default_factory=lambda: dict.fromkeys(("td", "reward", "rho"), (0.0, 1.0))
    )

    def __post_init__(self) -> None:
        if self.norm not in SCORE_NORMS:
            raise ReplayError(f"unknown score normalisation {self.norm!r}; valid: {', '.join(SCORE_NORMS)}")

    def refresh(self, td_abs: np.ndarray, rewards: np.ndarray, rho: np.ndarray) -> None:
        """Recompute the statistics from the stored transitions (|delta| of replayed ones only)."""
        self.stats = {
            "td": _moments(td_abs[np.isfinite(td_abs)]),
            "reward": _moments(rewards),
            "rho": _moments(rho),
        }

    def _z(self, name: str, values: np.ndarray) -> np.ndarray:
        mean, std = self.stats[name]
        return (values.astype(np.float64) - mean) / std

    def normalised_reward(self, rewards: np.ndarray) -> np.ndarray:
        """R_i under the selected normalisation."""
        if self.norm == "zscore":
            return self._z("reward", rewards)
        mean, std = self.stats["reward"]
        return np.sqrt((rewards.astype(np.float64) - mean) ** 2 / std)

    def __call__(self, td_abs: np.ndarray, rewards: np.ndarray, rho: np.ndarray) -> np.ndarray:
        """Scores; a never-replayed transition has td_abs = inf and scores +inf (top rank)."""
        unseen = np.isinf(td_abs)
        td = np.where(unseen, 0.0, td_abs)
        if self.norm == "zscore":
            scores = self.k1 * self._z("td", td) + self.k2 * self._z("reward", rewards) + self.k3 * self._z("rho", rho)
        else:
            scores = self.k1 * td + self.k2 * self.normalised_reward(rewards) + self.k3 * rho.astype(np.float64)
        scores[unseen] = np.inf
        return scores

    def state(self) -> dict[str, list[float]]:
        return {name: list(moments) for name, moments in self.stats.items()}

    def load(self, state: dict[str, list[float]]) -> None:
        self.stats = {name: (float(mean), float(std)) for name, (mean, std) in state.items()}
