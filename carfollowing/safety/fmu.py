"""The safe distances as C signals of the monitor FMU, with their limits as FMU parameters.

Online, ``d_f_safe`` and ``d_b_safe`` are compiled with the scenario's limits folded in as
constants (:func:`~pomsrl.carfollowing.safety.signals.safe_distance_signals`). An exported
monitor FMU must let the user of another tool set those limits, so here the same CasADi
expressions take the limits as symbols: CasADi generates C of the speeds *and* the limits,
and every limit becomes a fixed FMU parameter whose start value is the scenario's. With the
start values the FMU computes what the online monitor computes (both evaluate the same
expression graph in IEEE double; the tests compare them float for float).
"""

from __future__ import annotations

from collections.abc import Iterable

import casadi as ca

from pomsrl.carfollowing.safety.params import SafeDistanceParams
from pomsrl.carfollowing.safety.signals import SIGNAL_INPUTS, check_variant
from pomsrl.monitor.fmu import CasadiDefinition, CParameter, CSignal, casadi_c_signals
from pomsrl.monitor.safety.errors import SafeDistanceError
from pomsrl.monitor.safety.kinematics import pair_function
from pomsrl.monitor.safety.paper import paper_front, paper_rear

# (unit, description, minimum, inclusive) of each limit that can become an FMU parameter.
_LIMITS: dict[str, tuple[str, str, float, bool]] = {
    "t_react": ("s", "reaction time of every follower before it brakes", 0.0, False),
    "a_react": ("m/s2", "largest acceleration of a follower during its reaction", 0.0, True),
    "b_ego_min": ("m/s2", "deceleration the ego guarantees when it brakes behind the front car", 0.0, False),
    "b_ego_max": ("m/s2", "strongest deceleration of the ego, ahead of the rear car", 0.0, False),
    "b_front_max": ("m/s2", "strongest deceleration of the front car", 0.0, False),
    "b_rear_min": ("m/s2", "deceleration the rear car guarantees when it brakes", 0.0, False),
    "eps_v": ("m/s", "bound on the disturbance of every measured speed", 0.0, True),
    "eps_d": ("m", "bound on the disturbance of every measured distance", 0.0, True),
    "v_max": ("m/s", "speed limit of the paper's rear formula", 0.0, False),
    "a_max": ("m/s2", "the one braking limit of the paper's formulas", 0.0, False),
}
# The limits each signal reads, in the order of its CasADi arguments after the two speeds.
_DERIVED_LIMITS = {
    "d_f_safe": ("t_react", "a_react", "b_ego_min", "b_front_max", "eps_v", "eps_d"),
    "d_b_safe": ("t_react", "a_react", "b_rear_min", "b_ego_max", "eps_v", "eps_d"),
}
_PAPER_LIMITS = {"d_f_safe": ("t_react", "a_max", "eps_v"), "d_b_safe": ("t_react", "a_max", "eps_v", "v_max")}


def _parameter(name: str, params: SafeDistanceParams) -> CParameter:
    unit, description, minimum, inclusive = _LIMITS[name]
    start = params.paper_a_max() if name == "a_max" else getattr(params, name)
    return CParameter(name, float(start), unit, description, minimum, inclusive)


def _expression(name: str, variant: str, speeds: list[ca.SX], limits: list[ca.SX]) -> ca.SX:
    if variant == "derived":
        return pair_function()(*speeds, *limits)
    # The printed formulas are plain arithmetic, valid on symbols as on the floats they are typed for.
    if name == "d_f_safe":
        return paper_front(*speeds, *limits)  # type: ignore[arg-type]
    return paper_rear(*speeds, *limits)  # type: ignore[arg-type]


def safe_distance_c_signals(
    params: SafeDistanceParams, variant: str = "derived", names: Iterable[str] = tuple(SIGNAL_INPUTS)
) -> list[CSignal]:
    """``names`` (default both distances) as C signals reading the measured speeds and the limits.

    :param params: the limits, e.g. :meth:`SafeDistanceParams.from_scenario`; they are the
        parameters' start values.
    :param variant: ``"derived"`` or ``"paper"``, as for the online signals.
    """
    check_variant(variant)
    definitions = []
    used: dict[str, CParameter] = {}
    for name in names:
        if name not in SIGNAL_INPUTS:
            raise SafeDistanceError(f"unknown safe-distance signal {name!r}; known: {', '.join(SIGNAL_INPUTS)}")
        limits = (_DERIVED_LIMITS if variant == "derived" else _PAPER_LIMITS)[name]
        speeds = [ca.SX.sym(n) for n in SIGNAL_INPUTS[name]]
        symbols = [ca.SX.sym(n) for n in limits]
        function = ca.Function(name, [*speeds, *symbols], [_expression(name, variant, speeds, symbols)])
        definitions.append(
            CasadiDefinition(
                name,
                function,
                (*SIGNAL_INPUTS[name], *limits),
                f"{variant} safe gap of the pair ({', '.join(SIGNAL_INPUTS[name])}), CasADi-generated C",
            )
        )
        for limit in limits:
            used.setdefault(limit, _parameter(limit, params))
    return casadi_c_signals(definitions, list(used.values()))
