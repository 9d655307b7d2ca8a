"""Per-episode statistics shared by training and evaluation, and reading rho from ``info``.

Robustness arrives as ``info[rho_key]`` each step when a monitor is attached. When the key is
absent (e.g. Pendulum), a run that needs it (eta != 0, or RPER with k3 != 0) stops with a clear
error at the first step; a run that does not need it stores rho = 0 and reports no robustness.
A non-finite value (an env reports NaN on a step it could not monitor, e.g. after an FMU
failure) counts as "no robustness for this step": rho = 0 is stored and the step is left out of
the robustness statistics, so one failed step cannot turn the losses into NaN.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pomsrl.agents.errors import MissingRobustnessError


def read_rho(info: Mapping[str, Any], key: str, required: bool, env_id: str) -> float | None:
    """The step's robustness, None if absent and not required."""
    value = info.get(key)
    if value is None:
        if required:
            raise MissingRobustnessError(
                f"this run uses robustness (eta != 0 or RPER with k3 != 0) but env {env_id!r} reports no "
                f"info[{key!r}]; attach a monitor to the env, or train algo 'ddpg' (or set eta = 0 and "
                f"replay.k3 = 0)"
            )
        return None
    rho = float(value)
    return rho if math.isfinite(rho) else None


@dataclass
class EpisodeStats:
    """Accumulates one episode; ``row()`` gives the metrics row."""

    episode: int
    episode_return: float = 0.0
    length: int = 0
    rho_sum: float = 0.0
    rho_steps: int = 0
    violations: int = 0
    collisions: int = 0
    shield_interventions: int = 0

    def record(self, reward: float, rho: float | None, info: Mapping[str, Any], intervened: bool) -> None:
        self.episode_return += float(reward)
        self.length += 1
        if rho is not None:
            self.rho_sum += rho
            self.rho_steps += 1
            self.violations += rho < 0
        self.collisions += bool(info.get("collision", False))
        self.shield_interventions += intervened

    def row(self) -> dict[str, Any]:
        rho_mean = self.rho_sum / self.rho_steps if self.rho_steps else math.nan
        violation_rate = self.violations / self.rho_steps if self.rho_steps else math.nan
        return {
            "episode": self.episode,
            "return": self.episode_return,
            "length": self.length,
            "rho_mean": rho_mean,
            "violation_rate": violation_rate,
            "collisions": self.collisions,
            "shield_interventions": self.shield_interventions,
        }
