"""The car-following reward of the paper (Sec. 4.2.2), read coherently.

The paper prints ``R_v = exp(-(v_max - v)^2)`` for ``v <= v_max`` and ``-1`` above,
``R_l = exp(-d_mid)`` and ``R_c = -1000`` on collision, ``R = R_v + R_l + R_c``. The speed
term is a Gaussian bump at ``v_max`` with unit width in m/s, so a car 2 m/s below the limit
earns almost nothing; :attr:`RewardConfig.speed_width` (default 1.0: the printed form)
widens it without changing its shape. ``d_mid`` is the absolute lateral offset from the lane
centre. The paper names collisions only; the environment also applies R_c when the car leaves
the road (a crash into the roadside): without it, ending an episode early by steering off the
road costs nothing but the lost future reward, and early DDPG policies learn exactly that.
Robustness shaping ``r* = r + eta * rho`` is applied by the environment, which owns the
monitor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class RewardConfig:
    """Constants of the reward; defaults reproduce the printed form."""

    v_max: float = 25.0
    """Speed limit and target speed (m/s)."""
    speed_width: float = 1.0
    """Width of the speed bump (m/s); the paper's printed form is 1."""
    collision_penalty: float = -1000.0
    """R_c on a crash (collision or leaving the road)."""


def speed_reward(v: float, config: RewardConfig) -> float:
    """R_v: ``exp(-((v_max - v) / width)^2)`` up to the limit, ``-1`` above it."""
    if v > config.v_max:
        return -1.0
    return math.exp(-(((config.v_max - v) / config.speed_width) ** 2))


def lane_reward(lateral_offset: float) -> float:
    """R_l = exp(-d_mid) with d_mid = |lateral offset from the lane centre| (m)."""
    return math.exp(-abs(lateral_offset))


def car_following_reward(v: float, lateral_offset: float, collided: bool, config: RewardConfig) -> float:
    """R = R_v + R_l + R_c."""
    collision = config.collision_penalty if collided else 0.0
    return speed_reward(v, config) + lane_reward(lateral_offset) + collision
