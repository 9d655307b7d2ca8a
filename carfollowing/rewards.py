"""Rewards of the car-following task: the default that ranks behaviours as a user would, and the paper's.

**following** (default). Per step, with v the ego's true speed, d_f the true front gap and
d_mid the lateral offset from the lane centre:

- R_v = v / v_max up to the speed limit v_max, then falling linearly to -1 at 1.2 v_max
  (progress pays; speeding costs);
- R_h = -clip(1 - (d_f / v) / time_headway, 0, 1): a penalty that grows from 0 at the time
  gap ``time_headway`` to -1 at zero gap (keeping a following distance pays);
- R_l = -(d_mid / lane_half_width)^2: 0 in the centre, -1 at the edge of the lane;
- R_c = crash_penalty on a crash (a collision or leaving the road), which ends the episode.

Standing still earns 0 per step, so following the leader safely (the IDM controller) scores
clearly above stopping in the lane. The crash penalty defaults to minus the number of steps of
an episode, more than any episode can earn (R_v <= 1 per step), so every crash scores below
standing still; ``tests/carfollowing/test_rewards.py`` checks the ranking on fixed seeds.

**paper** (Sec. 4.2.2, as printed): R_v = exp(-(v_max - v)^2 / width^2) up to v_max and -1 above,
R_l = exp(-d_mid), R_c = -1000 on collision; R = R_v + R_l + R_c. Its lane term pays about 1
per step for any car in the lane, moving or not, and its speed bump of width 1 m/s pays
nothing 2 m/s below the limit, so "brake to a stop and stand in the lane" is as good as
driving (measured: 300.0 against 300.2 for IDM); it is kept to reproduce the paper.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, Protocol

from pomsrl.carfollowing.defaults import ROAD_SPEED_LIMIT
from pomsrl.cosim.errors import ScenarioError
from pomsrl.errors import check_known_keys

REWARD_SIGNALS = ("v_true", "d_f_true", "lat_offset")
"""Signals of the scenario a reward reads: the ego's true speed, true front gap, lateral offset."""


class Reward(Protocol):
    """Reward of one step from the true signals and whether the step ended in a crash."""

    @property
    def crash_penalty(self) -> float | None: ...

    def __call__(self, v: float, gap: float, lateral_offset: float, crashed: bool) -> float: ...


@dataclass(frozen=True)
class FollowingReward:
    """The default reward (see the module docstring)."""

    v_max: float = ROAD_SPEED_LIMIT
    """Speed limit and target speed (m/s); the paper's 15 m/s (Sec. 4.3)."""
    time_headway: float = 1.5
    """Time gap to the front car below which following is penalised (s)."""
    lane_half_width: float = 1.75
    """Half the lane width (m): the lane penalty reaches -1 there."""
    crash_penalty: float | None = None
    """R_c; None = minus the episode's number of steps (set by the environment)."""

    def __call__(self, v: float, gap: float, lateral_offset: float, crashed: bool) -> float:
        speed = v / self.v_max if v <= self.v_max else max(-1.0, 1.0 - 10.0 * (v / self.v_max - 1.0))
        time_gap = gap / v if v > 1e-6 else math.inf
        headway = -min(max(1.0 - time_gap / self.time_headway, 0.0), 1.0)
        lane = -((lateral_offset / self.lane_half_width) ** 2)
        return speed + headway + lane + (float(self.crash_penalty or 0.0) if crashed else 0.0)


@dataclass(frozen=True)
class PaperReward:
    """The paper's printed reward (see the module docstring)."""

    v_max: float = ROAD_SPEED_LIMIT
    """Speed limit (m/s): the bump's peak; above it R_v = -1."""
    speed_width: float = 1.0
    """Width of the speed bump (m/s); the printed form is 1."""
    crash_penalty: float | None = -1000.0
    """R_c on a crash."""

    def __call__(self, v: float, gap: float, lateral_offset: float, crashed: bool) -> float:
        speed = -1.0 if v > self.v_max else math.exp(-(((self.v_max - v) / self.speed_width) ** 2))
        return speed + math.exp(-abs(lateral_offset)) + (float(self.crash_penalty or 0.0) if crashed else 0.0)


REWARDS: dict[str, type[FollowingReward] | type[PaperReward]] = {"following": FollowingReward, "paper": PaperReward}
"""Rewards by the name ``reward.kind`` takes."""


def make_reward(table: Mapping[str, Any], episode_steps: int) -> Reward:
    """The reward a ``reward`` table names (``kind`` and that reward's fields), refused by name if unknown.

    A crash penalty left at None becomes ``-episode_steps``.
    """
    values = dict(table)
    kind = values.pop("kind", "following")
    if kind not in REWARDS:
        raise ScenarioError(f"unknown reward kind {kind!r}; valid: {', '.join(REWARDS)}")
    cls = REWARDS[kind]
    check_known_keys(values, sorted(f.name for f in fields(cls)), f"of reward {kind!r}", ScenarioError, what="option")
    reward = cls(**values)
    if reward.crash_penalty is None:
        reward = cls(**{**values, "crash_penalty": -float(episode_steps)})
    return reward
