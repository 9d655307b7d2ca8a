"""Per-episode statistics shared by training and evaluation, and reading rho from ``info``.

Why an episode ended is recorded as one outcome: the name of the environment's termination
condition when it reports one (``info["terminated_by"]``: the car-following env says
``collision_front``, ``collision_rear`` or ``off_road``), ``fmu_error`` / ``monitor_error``
for a failed step, ``terminated`` for an environment that names no reason, and
``time_limit`` for a truncation. Collisions are the outcomes starting with ``collision``;
leaving the road is counted apart.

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


TIME_LIMIT = "time_limit"
OUTCOMES = ("collision", "off_road", TIME_LIMIT)
"""The outcome groups the metrics count (``collision`` stands for every ``collision_*``)."""
FAILURES = ("fmu_error", "monitor_error")
"""Outcomes of an episode cut short by a failing FMU or monitor, not by what the agent did."""


def outcome(info: Mapping[str, Any], terminated: bool, truncated: bool) -> str | None:
    """Why the episode ended on this step, or None while it goes on."""
    for key in FAILURES:
        if info.get(key):
            return key
    if terminated:
        return str(info.get("terminated_by") or "terminated")
    return TIME_LIMIT if truncated else None


def is_termination(ended_by: str) -> bool:
    """Whether an episode that ended so was ended by the environment itself: not by the time
    limit, not by a failing FMU or monitor, and ended at all ("" is an episode still running)."""
    return ended_by not in ("", TIME_LIMIT, *FAILURES)


def outcome_group(ended_by: str) -> str:
    """The counted group of an outcome: collision, off_road, time_limit, or the outcome itself."""
    return "collision" if ended_by.startswith("collision") else ended_by


@dataclass
class EpisodeStats:
    """Accumulates one episode; ``row()`` gives the metrics row."""

    episode: int
    episode_return: float = 0.0
    length: int = 0
    rho_sum: float = 0.0
    rho_steps: int = 0
    violations: int = 0
    shield_interventions: int = 0
    ended_by: str = ""

    def record(self, reward: float, rho: float | None, intervened: bool, ended_by: str | None) -> None:
        self.episode_return += float(reward)
        self.length += 1
        if rho is not None:
            self.rho_sum += rho
            self.rho_steps += 1
            self.violations += rho < 0
        self.shield_interventions += intervened
        if ended_by is not None:
            self.ended_by = ended_by

    def row(self) -> dict[str, Any]:
        rho_mean = self.rho_sum / self.rho_steps if self.rho_steps else math.nan
        violation_rate = self.violations / self.rho_steps if self.rho_steps else math.nan
        group = outcome_group(self.ended_by)
        return {
            "episode": self.episode,
            "return": self.episode_return,
            "length": self.length,
            "rho_mean": rho_mean,
            "violation_rate": violation_rate,
            "ended_by": self.ended_by,
            **{name: int(group == name) for name in OUTCOMES},
            "shield_interventions": self.shield_interventions,
        }

    def state(self) -> dict[str, Any]:
        return dict(self.__dict__)

    @classmethod
    def from_state(cls, state: Mapping[str, Any]) -> EpisodeStats:
        return cls(**state)
