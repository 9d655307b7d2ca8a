"""Safe distances between a braking follower and its leader, derived with CasADi.

The generic half of the safe-distance work: the worst-case braking kinematics of one pair
(:func:`pair_function`, RSS-style, with reaction time and a bounded disturbance), the
paper's printed pair formulas, an independent worst-case simulation and the closed forms that
check the derivation, and :class:`CompiledFunction`, which turns any scalar CasADi function
into a derived signal fast enough for the online monitor. Which pairs a system has and their
limits belong to the system: the car-following case study builds ``d_f_safe`` and ``d_b_safe``
from these (:mod:`pomsrl.carfollowing.safety`). See docs/safe_distances.md.
"""

from pomsrl.monitor.safety.codegen import CompiledFunction
from pomsrl.monitor.safety.errors import SafeDistanceError
from pomsrl.monitor.safety.kinematics import PAIR_INPUTS, PairParams, pair_function

__all__ = ["PAIR_INPUTS", "CompiledFunction", "PairParams", "SafeDistanceError", "pair_function"]
