"""The case study's safe distances ``d_f_safe`` and ``d_b_safe``: limits, signals, verification.

``SafeDistanceParams.from_scenario(scenario)`` reads the braking limits and disturbance bounds
from the scenario's start values; ``safe_distance_signals(params, variant)`` gives the monitor
the two distances as compiled derived signals (from :mod:`pomsrl.monitor.safety`'s CasADi
derivation); ``pomsrl derive --verify`` checks them against closed forms and a worst-case
simulation. See docs/safe_distances.md.
"""

from pomsrl.carfollowing.safety.params import SCENARIO_LIMITS, SafeDistanceParams
from pomsrl.carfollowing.safety.signals import (
    SIGNAL_INPUTS,
    VARIANTS,
    jacobian_function,
    safe_distance_signals,
    safe_distances,
    signal_function,
)
from pomsrl.monitor.safety.errors import SafeDistanceError

__all__ = [
    "SCENARIO_LIMITS",
    "SIGNAL_INPUTS",
    "SafeDistanceError",
    "SafeDistanceParams",
    "VARIANTS",
    "jacobian_function",
    "safe_distance_signals",
    "safe_distances",
    "signal_function",
]
