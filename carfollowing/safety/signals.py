"""The safe distances as the monitor's derived signals, plus their Jacobians.

``d_f_safe`` is the pair (follower = ego, leader = front car); ``d_b_safe`` the pair
(follower = rear car, leader = ego). Inputs are the *measured* speeds ``v`` (ego),
``v_f`` (front) and ``v_b`` (rear), listed follower first; the disturbance bounds and
the braking limits come from :class:`SafeDistanceParams` and are folded into the
compiled code as constants.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import casadi as ca

from pomsrl.carfollowing.safety.params import SafeDistanceParams
from pomsrl.cosim.scenario import Scenario
from pomsrl.monitor.derived import DerivedSignal
from pomsrl.monitor.safety.codegen import CompiledFunction
from pomsrl.monitor.safety.errors import SafeDistanceError
from pomsrl.monitor.safety.kinematics import pair_function
from pomsrl.monitor.safety.paper import paper_front, paper_rear

SIGNAL_INPUTS: dict[str, tuple[str, str]] = {"d_f_safe": ("v", "v_f"), "d_b_safe": ("v_b", "v")}
VARIANTS: tuple[str, ...] = ("derived", "paper")

_DESCRIPTIONS = {
    ("derived", "d_f_safe"): "ego->front safe gap: min over the braking manoeuvre, worst-case eps (CasADi-derived)",
    ("derived", "d_b_safe"): "rear->ego safe gap: min over the braking manoeuvre, worst-case eps (CasADi-derived)",
    ("paper", "d_f_safe"): "ego->front safe gap as printed in the paper (formula 16)",
    ("paper", "d_b_safe"): "rear->ego safe gap as printed in the paper (formula 16)",
}


def check_variant(variant: str) -> None:
    """Refuse an unknown variant with the list of known ones."""
    if variant not in VARIANTS:
        raise SafeDistanceError(f"unknown safe-distance variant {variant!r}; known: {', '.join(VARIANTS)}")


def signal_expression(
    params: SafeDistanceParams,
    name: str,
    variant: str,
    follow: ca.SX,
    lead: ca.SX,
    eps_v: float | ca.SX,
    eps_d: float | ca.SX,
) -> ca.SX:
    """``name``'s distance in ``variant`` as SX of the follower's and leader's measured speeds.

    ``eps_v``/``eps_d`` may be numbers or symbols (symbols for Jacobians w.r.t. them).
    """
    check_variant(variant)
    pair = params.pair(name)
    if variant == "derived":
        return pair_function()(follow, lead, pair.t_react, pair.a_react, pair.b_follow, pair.b_lead, eps_v, eps_d)
    a_max = params.paper_a_max()
    if name == "d_f_safe":
        return paper_front(follow, lead, params.t_react, a_max, eps_v)
    return paper_rear(follow, lead, params.t_react, a_max, eps_v, params.v_max)


def signal_function(params: SafeDistanceParams, name: str, variant: str = "derived") -> ca.Function:
    """A CasADi Function of the two measured speeds (the reference the fast path is checked against)."""
    inputs = SIGNAL_INPUTS.get(name)
    if inputs is None:
        raise SafeDistanceError(f"unknown safe-distance signal {name!r}; known: {', '.join(SIGNAL_INPUTS)}")
    follow, lead = ca.SX.sym(inputs[0]), ca.SX.sym(inputs[1])
    value = signal_expression(params, name, variant, follow, lead, params.eps_v, params.eps_d)
    return ca.Function(name, [follow, lead], [value], list(inputs), [name])


def jacobian_function(params: SafeDistanceParams, name: str, variant: str = "derived") -> ca.Function:
    """CasADi Function ``(speeds..., eps_v, eps_d) -> (value, gradient)``, for sensitivity reports.

    The gradient is a 1x4 row w.r.t. (follower speed, leader speed, eps_v, eps_d). Where the
    maximum is attained at t = 0 (gap requirement clipped to ``eps_d``) the speed entries
    are exactly zero.
    """
    signal_function(params, name, variant)  # validates name and variant
    inputs = [*SIGNAL_INPUTS[name], "eps_v", "eps_d"]
    symbols = [ca.SX.sym(n) for n in inputs]
    value = signal_expression(params, name, variant, *symbols)
    gradient = ca.jacobian(value, ca.vertcat(*symbols))
    return ca.Function(f"{name}_jacobian", symbols, [value, gradient], inputs, [name, "gradient"])


def safe_distance_signals(
    params: SafeDistanceParams, variant: str = "derived", cache_dir: Path | None = None
) -> list[DerivedSignal]:
    """``d_f_safe`` and ``d_b_safe`` for the monitor, evaluated by compiled C.

    :param params: the physical limits (:meth:`SafeDistanceParams.from_scenario`).
    :param variant: ``"derived"`` (default; minimum over the manoeuvre, worst-case
        disturbance) or ``"paper"`` (the printed formulas, for reproducing the paper).
    :param cache_dir: where compiled modules live; default ``$POMSRL_CACHE/safety``.
    """
    signals = []
    for name, inputs in SIGNAL_INPUTS.items():
        compiled = CompiledFunction(signal_function(params, name, variant), cache_dir)
        limits = ", ".join(f"{key}={value!r}" for key, value in asdict(params.pair(name)).items())
        if variant == "paper":  # the printed rear formula also reads the speed limit
            limits += f", v_max={params.v_max!r}"
        description = f"{_DESCRIPTIONS[variant, name]}; limits {limits}"
        signals.append(DerivedSignal(name, inputs, compiled.call, description))
    return signals


def safe_distances(scenario: Scenario) -> list[DerivedSignal]:
    """``d_f_safe`` and ``d_b_safe`` with ``scenario``'s limits: what a task file's
    ``[spec] derived_from = "pomsrl.carfollowing.safety:safe_distances"`` gives its monitor (the
    CasADi derivation, as pomsrl/CarFollowing-v0 by default)."""
    return safe_distance_signals(SafeDistanceParams.from_scenario(scenario, None, "[spec] derived_from"))
