"""How robustness enters the learner: a bounded transform of rho, for shaping and for RPER.

Raw robustness is in the units of the spec (metres for the car-following spec, with a 1st to
99th percentile of about -32 to +25 m in training) while the task reward is of order 1 per
step: added raw, eta * rho would drown the reward on almost every transition. The default
transform ``tanh(rho / rho_scale)`` keeps the sign (satisfied > 0, violated < 0), is linear for
|rho| << rho_scale and saturates at +-1, so eta is the largest share of a step's reward the
spec can claim. ``clip`` bounds rho to [-rho_scale, rho_scale]; ``raw`` is the paper's literal
``r + eta * rho``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

SHAPINGS: dict[str, Callable[[float, float], float]] = {
    "tanh": lambda rho, scale: math.tanh(rho / scale),
    "clip": lambda rho, scale: min(max(rho, -scale), scale),
    "raw": lambda rho, scale: rho,
}
"""Transforms of rho by the name ``shaping`` in the run config."""


def robustness_term(rho: float, shaping: str, scale: float) -> float:
    """rho as the learner uses it (shaping ``eta * term`` and RPER's robustness score)."""
    return SHAPINGS[shaping](rho, scale)
