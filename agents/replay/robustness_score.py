"""The paper's experience score: k1 |delta| + k2 R_norm + k3 rho (its equation 10).

Reward normalisation (the paper's equation 9), two readings:

- ``"zscore"`` (default, the coherent reading): R_i = (r_i - mean) / std over the stored
  rewards. The text says the reward is "mapped to the range of a standard normal
  distribution", which is exactly this; it keeps the sign, so good rewards score high.
- ``"printed"``: R_i = sqrt((r_i - mean)^2 / sigma) with sigma the standard deviation, as
  printed. It discards the sign (a very bad reward scores like a very good one) and mixes
  units (|r - mean| / sqrt(std)); kept selectable to reproduce the paper literally.

Mean and standard deviation are taken over all stored transitions at each refresh (every K
updates, together with the re-sort) and held fixed in between.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pomsrl.agents.errors import ReplayError

REWARD_NORMS = ("zscore", "printed")


@dataclass
class RobustnessScore:
    """Score function of the RPER buffer and its running reward statistics."""

    k1: float = 1.0
    k2: float = 1.0
    k3: float = 1.0
    reward_norm: str = "zscore"
    mean: float = 0.0
    std: float = 1.0

    def __post_init__(self) -> None:
        if self.reward_norm not in REWARD_NORMS:
            raise ReplayError(f"unknown reward normalisation {self.reward_norm!r}; valid: {', '.join(REWARD_NORMS)}")

    def refresh(self, rewards: np.ndarray) -> None:
        """Recompute mean and std from the stored rewards (std floored to avoid 0)."""
        if len(rewards):
            self.mean = float(np.mean(rewards, dtype=np.float64))
            self.std = max(float(np.std(rewards, dtype=np.float64)), 1e-8)

    def normalised_reward(self, rewards: np.ndarray) -> np.ndarray:
        """R_i under the selected reading."""
        deviation = rewards.astype(np.float64) - self.mean
        if self.reward_norm == "zscore":
            return deviation / self.std
        return np.sqrt(deviation**2 / self.std)

    def __call__(self, td_abs: np.ndarray, rewards: np.ndarray, rho: np.ndarray) -> np.ndarray:
        """Scores; a never-replayed transition has td_abs = inf and scores +inf (top rank)."""
        unseen = np.isinf(td_abs)
        scores = (
            self.k1 * np.where(unseen, 0.0, td_abs)
            + self.k2 * self.normalised_reward(rewards)
            + self.k3 * rho.astype(np.float64)
        )
        scores[unseen] = np.inf
        return scores

    def state(self) -> dict[str, float]:
        return {"mean": self.mean, "std": self.std}
