"""Safe distances for the car-following spec: derived with CasADi, verifiable, fast.

``safe_distance_signals(params, variant)`` gives the monitor ``d_f_safe`` and
``d_b_safe`` as compiled derived signals; ``pomsrl derive --verify`` checks the derivation
against closed forms and a worst-case simulation. See ``docs/safe_distances.md``.
"""

from monitor.safety.errors import SafeDistanceError
from monitor.safety.params import PairParams, SafeDistanceParams
from monitor.safety.signals import (
    SIGNAL_INPUTS,
    VARIANTS,
    jacobian_function,
    safe_distance_signals,
    signal_function,
)

__all__ = [
    "PairParams",
    "SIGNAL_INPUTS",
    "SafeDistanceError",
    "SafeDistanceParams",
    "VARIANTS",
    "jacobian_function",
    "safe_distance_signals",
    "signal_function",
]
