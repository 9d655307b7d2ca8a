"""``pomsrl derive --verify``: evidence that the safe distances are right, as a report.

Five kinds of evidence, each a :class:`Check` that passes or fails:

1. Equality with the hand-derived closed form (and with RSS where its assumptions hold) by
   numeric sampling: random points and points placed on every switching surface (stopping
   times, end of reaction, equal braking, the clip at zero). CasADi's ``is_equal`` and
   ``simplify`` only compare expression graphs: in CasADi 3.8.2 ``is_equal((x+y)**2,
   x**2+2*x*y+y**2, 100)`` is False and ``simplify`` leaves their difference unreduced, let
   alone ``fmax``/``if_else`` branches, so they prove nothing here and are not used.
2. Physical properties: non-negative, monotone in the speeds, zero sensitivity to speeds
   where the requirement is clipped, and the disturbance's worst case at the box corner.
3. Worst-case simulation (:mod:`monitor.safety.simulate`) over a grid of measured speeds:
   no collision from ``d_safe + delta``, a collision from ``d_safe - delta``.
4. The compiled fast path equals the CasADi expression.
5. Optionally, the real Vehicle FMU (:mod:`monitor.safety.fmu_check`) reproduces it.

The paper's formulas go through the same simulation; their failures are *findings*, not
failed checks, because they are expected.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from pomsrl.carfollowing.safety.params import SafeDistanceParams
from pomsrl.carfollowing.safety.signals import SIGNAL_INPUTS, signal_function
from pomsrl.monitor.safety.closed_form import closed_form_distance, rss_distance
from pomsrl.monitor.safety.codegen import CompiledFunction
from pomsrl.monitor.safety.errors import SafeDistanceError
from pomsrl.monitor.safety.kinematics import PAIR_INPUTS, PairParams, pair_function
from pomsrl.monitor.safety.samples import boundary_samples, random_samples
from pomsrl.monitor.safety.simulate import Manoeuvres, simulate_min_gap, simulate_min_gap_euler

log = logging.getLogger(__name__)


def default_param_sets() -> dict[str, SafeDistanceParams]:
    """Parameter sets the simulation covers; each exercises a different branch of the physics.

    ``default`` is what the shipped scenario states; ``disturbed`` adds a sensor disturbance.
    """
    from pomsrl.carfollowing.defaults import DEFAULT_SCENARIO
    from pomsrl.cosim.scenario import load_scenario

    default = SafeDistanceParams.from_scenario(load_scenario(DEFAULT_SCENARIO))
    return {
        "default": default,
        "disturbed": replace(default, eps_v=1.0, eps_d=1.0),
        "rss": SafeDistanceParams(
            t_react=0.5, a_react=3.0, b_ego_min=4.0, b_ego_max=8.0, b_front_max=8.0, b_rear_min=4.0
        ),
        "hard_follower": SafeDistanceParams(
            t_react=0.75,
            a_react=1.0,
            b_ego_min=8.0,
            b_ego_max=8.0,
            b_front_max=4.0,
            b_rear_min=9.5,
            eps_v=0.5,
            eps_d=0.25,
        ),
    }


METHOD = (
    "Equality is checked numerically: the CasADi expression (evaluated by CasADi) against a "
    "hand-derived numpy closed form and RSS, at random points and on every switching surface "
    "(nudged by +-1e-9), max relative error reported. CasADi's is_equal/simplify compare "
    "expression graphs (they cannot even show (x+y)^2 = x^2+2xy+y^2, let alone fmax/if_else "
    "branches), so they are not used. "
    "Soundness and tightness come from an independent forward simulation with exact "
    "constant-acceleration steps and located events (reaction end, stops)."
)

REL_TOL = 1e-9  # formula agreement, relative to max(1 m, |value|)
GAP_TOL = 1e-9  # simulation vs formula, metres


@dataclass
class Check:
    """One verified property: what was checked, whether it held, and the numbers behind it."""

    name: str
    passed: bool
    detail: str
    metrics: dict[str, Any] = field(default_factory=dict)


@dataclass
class VerifyConfig:
    """What ``verify`` covers; the defaults are what ``pomsrl derive --verify`` runs.

    :param param_sets: named parameter sets for the simulation and fast-path checks.
    :param v_top: the speed grid runs 0..v_top for both cars (m/s).
    :param grid_step: grid spacing (m/s).
    :param deltas: offsets from d_safe for the collision checks (m).
    :param samples: random points for the closed-form and physical checks.
    :param dt: the simulation's communication step (s); events split it.
    :param seed: of the random sampling.
    :param fmu: a built ``Vehicle.fmu`` for the cross-check on the real model; None skips it.
    """

    param_sets: Mapping[str, SafeDistanceParams] = field(default_factory=default_param_sets)
    v_top: float = 40.0
    grid_step: float = 0.5
    deltas: Sequence[float] = (1.0, 0.1, 0.01)
    samples: int = 20000
    dt: float = 0.1
    seed: int = 0
    fmu: Path | None = None

    def __post_init__(self) -> None:
        if not self.param_sets:
            raise SafeDistanceError("VerifyConfig.param_sets is empty; give at least one parameter set")
        if self.v_top <= 0 or self.grid_step <= 0 or self.grid_step > self.v_top:
            raise SafeDistanceError(
                f"speed grid 0..{self.v_top} step {self.grid_step} is empty; need 0 < grid_step <= v_top"
            )
        if not self.deltas or min(self.deltas) <= 0:
            raise SafeDistanceError(f"deltas={list(self.deltas)} must be positive distances in metres")
        if self.samples < 10 or self.dt <= 0:
            raise SafeDistanceError(f"need samples >= 10 and dt > 0, got samples={self.samples}, dt={self.dt}")

    def speeds(self) -> np.ndarray:
        """The grid of measured speeds shared by both cars."""
        return np.linspace(0.0, self.v_top, int(round(self.v_top / self.grid_step)) + 1)


def _pair_values(samples: Mapping[str, np.ndarray]) -> np.ndarray:
    """Evaluate the CasADi pair Function on columns of samples (CasADi's own VM, mapped)."""
    n = len(samples["v_follow"])
    mapped = pair_function().map(n)
    return np.asarray(mapped(*[samples[k][None, :] for k in PAIR_INPUTS])).ravel()


def _pair_gradients(samples: Mapping[str, np.ndarray]) -> np.ndarray:
    """Rows of d(pair distance)/d(PAIR_INPUTS) at each sample, by CasADi AD."""
    symbols = [ca.SX.sym(k) for k in PAIR_INPUTS]
    value = pair_function()(*symbols)
    jac = ca.Function("pair_jacobian", symbols, [ca.jacobian(value, ca.vertcat(*symbols))])
    n = len(samples["v_follow"])
    out = jac.map(n)(*[samples[k][None, :] for k in PAIR_INPUTS])
    # A map of a 1x8 Jacobian comes back as 1 x 8n, sample after sample.
    return np.asarray(out).reshape(n, len(PAIR_INPUTS))


def _relative_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b)))) if a.size else 0.0


def check_closed_form(config: VerifyConfig, rng: np.random.Generator) -> list[Check]:
    """Derivation vs the hand-derived closed form, and vs RSS where RSS's assumptions hold."""
    checks = []
    random = random_samples(config.samples, rng)
    derived = _pair_values(random)
    closed = closed_form_distance(*(random[k] for k in PAIR_INPUTS))
    error = _relative_error(derived, closed)
    checks.append(
        Check(
            "closed form, random points",
            error <= REL_TOL,
            f"max relative error {error:.3g} over {config.samples} random points (tolerance {REL_TOL:g})",
            {"max_relative_error": error, "points": config.samples},
        )
    )
    errors, counts = {}, {}
    for name, s in boundary_samples(max(config.samples // 20, 50), rng).items():
        if len(s["v_follow"]):
            errors[name] = _relative_error(_pair_values(s), closed_form_distance(*(s[k] for k in PAIR_INPUTS)))
            counts[name] = len(s["v_follow"])
    worst = max(errors.values())
    checks.append(
        Check(
            "closed form, switching surfaces",
            worst <= REL_TOL,
            f"max relative error {worst:.3g} over {len(errors) // 3} surfaces, each also nudged by "
            f"+-1e-9 m/s ({sum(counts.values())} points)",
            {"max_relative_error_by_surface": errors, "points_by_surface": counts},
        )
    )
    rss = rss_distance(*(random[k] for k in PAIR_INPUTS))
    regime = random["b_follow"] <= random["b_lead"]
    error = _relative_error(derived[regime], rss[regime])
    shortfall = derived[~regime] - rss[~regime]
    checks.append(
        Check(
            "RSS closed form where b_follow <= b_lead",
            error <= REL_TOL,
            f"max relative error {error:.3g} over {int(regime.sum())} points; where the follower "
            f"brakes harder RSS's at-rest value is short by up to {shortfall.max():.3g} m "
            f"({np.mean(shortfall > 0.01):.1%} of those points by more than 1 cm)",
            {
                "max_relative_error": error,
                "rss_max_shortfall_m": float(shortfall.max()),
                "rss_short_fraction": float(np.mean(shortfall > 0.01)),
            },
        )
    )
    return checks


def check_physics(config: VerifyConfig, rng: np.random.Generator) -> list[Check]:
    """Non-negativity, monotonicity, zero Jacobian where clipped, worst case of the disturbance."""
    s = random_samples(config.samples, rng)
    value = _pair_values(s)
    grad = dict(zip(PAIR_INPUTS, _pair_gradients(s).T))
    checks = []
    excess = value - s["eps_d"]
    checks.append(
        Check(
            "non-negative (d_safe >= eps_d >= 0)",
            bool(excess.min() >= -GAP_TOL),
            f"min of d_safe - eps_d is {excess.min():.3g} m over {config.samples} points",
            {"min_excess_m": float(excess.min())},
        )
    )
    signs = {
        "v_follow": grad["v_follow"].min() >= 0,
        "v_lead": grad["v_lead"].max() <= 0,
        "eps_v": grad["eps_v"].min() >= 0,
    }
    speeds = config.speeds()
    follow, lead = np.meshgrid(speeds, speeds, indexing="ij")
    first = next(iter(config.param_sets.values())).pair("d_f_safe")
    grid = {k: np.full(follow.size, getattr(first, k, 0.0)) for k in PAIR_INPUTS[2:]}
    on_grid = _pair_values({"v_follow": follow.ravel(), "v_lead": lead.ravel(), **grid}).reshape(follow.shape)
    rising = np.diff(on_grid, axis=0).min() >= -GAP_TOL
    falling = np.diff(on_grid, axis=1).max() <= GAP_TOL
    checks.append(
        Check(
            "monotone: up in follower speed and eps_v, down in leader speed",
            bool(all(signs.values()) and rising and falling),
            f"gradient signs hold at {config.samples} random points: "
            f"{ {k: bool(v) for k, v in signs.items()} }; along the grid lines: "
            f"follower {'rising' if rising else 'NOT rising'}, leader {'falling' if falling else 'NOT falling'}",
            {
                "min_d_dv_follow": float(grad["v_follow"].min()),
                "max_d_dv_lead": float(grad["v_lead"].max()),
                "min_d_deps_v": float(grad["eps_v"].min()),
            },
        )
    )
    core = closed_form_distance(*(s[k] for k in PAIR_INPUTS)) - s["eps_d"]
    u = np.maximum(s["v_follow"] + s["eps_v"], 0)
    w = np.maximum(s["v_lead"] - s["eps_v"], 0)
    rss_core = (
        u * s["t_react"]
        + s["a_react"] * s["t_react"] ** 2 / 2
        + (u + s["a_react"] * s["t_react"]) ** 2 / (2 * s["b_follow"])
        - w**2 / (2 * s["b_lead"])
    )
    clipped = (core == 0) & (rss_core < -0.1) & (s["v_lead"] - s["eps_v"] > 0.1)
    speed_grads = np.abs(np.stack([grad[k][clipped] for k in ("v_follow", "v_lead", "eps_v", "t_react")]))
    eps_d_grad = grad["eps_d"][clipped]
    zero = bool(clipped.any() and speed_grads.max(initial=0) == 0 and np.all(eps_d_grad == 1))
    checks.append(
        Check(
            "zero Jacobian in the clipped region",
            zero,
            f"at {int(clipped.sum())} clearly clipped points max |d/d(speeds, eps_v, t_react)| = "
            f"{speed_grads.max(initial=0):.3g} and d/d(eps_d) = 1 everywhere: {bool(np.all(eps_d_grad == 1))}",
            {"points": int(clipped.sum()), "max_abs_gradient": float(speed_grads.max(initial=0))},
        )
    )
    checks.append(_check_worst_case(rng, max(config.samples // 20, 50)))
    return checks


def _check_worst_case(rng: np.random.Generator, n: int, inside: int = 64) -> Check:
    """The eps-formula equals the worst eps=0 requirement over the whole disturbance box."""
    s = random_samples(n, rng)
    with_eps = _pair_values(s)

    def requirement(df: float, dl: float) -> np.ndarray:
        """The eps = 0 requirement of the true speeds ``v + df*eps_v`` (follower), ``v + dl*eps_v`` (leader)."""
        truth = dict(s, eps_v=np.zeros(n), eps_d=np.zeros(n))
        truth["v_follow"] = np.maximum(s["v_follow"] + df * s["eps_v"], 0)
        truth["v_lead"] = np.maximum(s["v_lead"] + dl * s["eps_v"], 0)
        return _pair_values(truth) + s["eps_d"]

    corner = requirement(1.0, -1.0)
    worst = np.maximum(np.full(n, -np.inf), corner)
    for _ in range(inside):
        df, dl = rng.uniform(-1, 1, 2)
        worst = np.maximum(worst, requirement(df, dl))
    above = float(np.max(worst - with_eps))
    corner_error = _relative_error(corner, with_eps)
    return Check(
        "disturbance worst case at the corner of the box",
        above <= GAP_TOL and corner_error <= REL_TOL,
        f"over {n} points x {inside} true speed pairs inside |eps| <= eps_v, no requirement exceeds "
        f"the formula (max excess {above:.3g} m); the corner (+eps follower, -eps leader) reproduces "
        f"it (relative error {corner_error:.3g})",
        {"max_excess_m": above, "corner_relative_error": corner_error},
    )


@dataclass
class GridOutcome:
    """Collision verdicts of one formula on the speed grid (arrays shaped like the grid)."""

    d_safe: np.ndarray
    required: np.ndarray
    unsafe: dict[float, np.ndarray]
    loose: dict[float, np.ndarray]


def simulate_grid(
    function: Callable[[np.ndarray, np.ndarray], np.ndarray],
    pair: PairParams,
    speeds: np.ndarray,
    deltas: Sequence[float],
    dt: float,
) -> GridOutcome:
    """Run the worst-case manoeuvre from ``d_safe +- delta`` at every grid point of measured speeds.

    The truth behind a measurement is taken at its worst: follower ``+eps_v``, leader
    ``-eps_v`` (clipped at 0), true gap ``eps_d`` below the measured one. ``unsafe`` marks a
    collision from ``max(d_safe, 0) + delta`` (the smallest physical gap the spec accepts),
    ``loose`` no collision from ``d_safe - delta`` (the formula asks for more than needed).
    """
    follow, lead = np.meshgrid(speeds, speeds, indexing="ij")
    d_safe = function(follow, lead)
    u = np.maximum(follow + pair.eps_v, 0.0)
    w = np.maximum(lead - pair.eps_v, 0.0)
    starts = [np.zeros_like(d_safe)]
    for delta in deltas:
        starts += [np.maximum(d_safe, 0.0) + delta - pair.eps_d, d_safe - delta - pair.eps_d]
    gaps = np.stack(starts)
    lowest = simulate_min_gap(
        Manoeuvres(gaps, u[None], w[None], pair.t_react, pair.a_react, pair.b_follow, pair.b_lead), dt
    )
    required = np.maximum(-lowest[0], 0.0) + pair.eps_d
    unsafe = {d: lowest[1 + 2 * i] < 0 for i, d in enumerate(deltas)}
    loose = {d: lowest[2 + 2 * i] >= 0 for i, d in enumerate(deltas)}
    return GridOutcome(d_safe, required, unsafe, loose)


def _grid_metrics(outcome: GridOutcome) -> dict[str, Any]:
    # A negative requirement accepts every physical gap, so it counts as 0 here.
    excess = np.maximum(outcome.d_safe, 0.0) - outcome.required
    return {
        "points": int(outcome.d_safe.size),
        "unsafe_points": {f"{d:g}": int(v.sum()) for d, v in outcome.unsafe.items()},
        "loose_points": {f"{d:g}": int(v.sum()) for d, v in outcome.loose.items()},
        "max_overestimate_m": float(excess.max()),
        "max_underestimate_m": float(max(-excess.min(), 0.0)),
    }


def check_simulation(config: VerifyConfig) -> tuple[list[Check], dict[str, Any], dict[str, GridOutcome]]:
    """Derived formulas must be sound and tight on the grid; the paper's are measured (findings)."""
    checks, findings, outcomes = [], {}, {}
    speeds = config.speeds()
    for set_name, params in config.param_sets.items():
        for signal in SIGNAL_INPUTS:
            pair = params.pair(signal)
            for variant in ("derived", "paper"):
                try:
                    reference = signal_function(params, signal, variant)
                except SafeDistanceError as refused:
                    if variant == "derived":
                        raise
                    findings[f"paper {signal} [{set_name}]"] = {"skipped": str(refused)}
                    continue
                compiled = CompiledFunction(reference)
                outcome = simulate_grid(compiled, pair, speeds, config.deltas, config.dt)
                outcomes[f"{variant} {signal} [{set_name}]"] = outcome
                metrics = _grid_metrics(outcome)
                label = f"{signal} [{set_name}]"
                if variant == "paper":
                    findings[f"paper {label}"] = metrics
                    continue
                bad = sum(metrics["unsafe_points"].values()) + sum(metrics["loose_points"].values())
                checks.append(
                    Check(
                        f"simulation: {label} sound and tight",
                        bad == 0,
                        f"{metrics['points']} grid points 0..{config.v_top:g} m/s, deltas "
                        f"{', '.join(f'{d:g}' for d in config.deltas)} m: collisions from d_safe+delta "
                        f"{metrics['unsafe_points']}, none from d_safe-delta {metrics['loose_points']}; "
                        f"formula minus simulated requirement in [{-metrics['max_underestimate_m']:.2g}, "
                        f"{metrics['max_overestimate_m']:.2g}] m",
                        metrics,
                    )
                )
                checks.append(_check_fast_path(reference, compiled, speeds, label))
    return checks, findings, outcomes


def _check_fast_path(reference: ca.Function, compiled: CompiledFunction, speeds: np.ndarray, label: str) -> Check:
    """The compiled C (array and scalar entries) equals CasADi's evaluation of the expression."""
    follow, lead = (a.ravel() for a in np.meshgrid(speeds, speeds, indexing="ij"))
    expected = np.asarray(reference.map(follow.size)(follow[None], lead[None])).ravel()
    batch = compiled(follow, lead)
    scalar = np.array([compiled(float(a), float(b)) for a, b in zip(follow[::37], lead[::37])])
    error = max(_relative_error(batch, expected), _relative_error(scalar, expected[::37]))
    return Check(
        f"fast path: {label} compiled C equals CasADi",
        error <= 1e-12,
        f"max relative difference {error:.3g} over {follow.size} grid points (scalar entry on every 37th)",
        {"max_relative_error": error, "module": str(compiled.path)},
    )


def check_simulator(config: VerifyConfig, rng: np.random.Generator) -> tuple[Check, dict[str, Any]]:
    """The event simulation does not depend on dt; naive semi-implicit Euler does (a finding)."""
    n = 4000
    u, w = rng.uniform(0, config.v_top, n), rng.uniform(0, config.v_top, n)
    spread, pitfall = 0.0, {}
    sets = default_param_sets()
    for set_name in ("default", "hard_follower"):
        pair = sets[set_name].pair("d_f_safe")
        limits = (pair.t_react, pair.a_react, pair.b_follow, pair.b_lead)
        required = closed_form_distance(u, w, *limits, 0, 0)
        for dt in (config.dt, 0.037, 1.0):
            lowest = simulate_min_gap(Manoeuvres(np.zeros(n), u, w, *limits), dt)
            spread = max(spread, float(np.max(np.abs(np.maximum(-lowest, 0) - required))))
        delta = min(config.deltas)
        gaps = np.stack([required + delta, required - delta])
        naive = simulate_min_gap_euler(Manoeuvres(gaps, u[None], w[None], *limits), config.dt)
        pitfall[set_name] = {
            "points": n,
            "delta_m": delta,
            "dt_s": config.dt,
            "t_react_s": pair.t_react,
            "missed_collisions": int(np.sum(naive[1] >= 0)),
            "false_collisions": int(np.sum(naive[0] < 0)),
        }
    check = Check(
        "simulator exact at any step (events located)",
        spread <= GAP_TOL,
        f"required gap from the simulation at dt = {config.dt:g}, 0.037 and 1 s matches the closed "
        f"form within {spread:.3g} m at {n} random speed pairs, for the 'default' and "
        "'hard_follower' limits (reaction time 0.75 s is not a multiple of those steps)",
        {"max_error_m": spread},
    )
    return check, pitfall


def check_fmu(path: Path, dt: float = 0.02, step: float = 5.0, v_top: float = 40.0) -> list[Check]:
    """The derived formula against two real Vehicle FMUs (see :mod:`monitor.safety.fmu_check`)."""
    from pomsrl.carfollowing.safety.fmu_check import FmuManoeuvre, fmu_requirements

    speeds = np.arange(0.0, v_top + step / 2, step)
    follow, lead = np.meshgrid(speeds, speeds, indexing="ij")
    checks = []
    exact = FmuManoeuvre(t_command=0.8, a_react=1.0, b_follow=8.0, b_lead=4.0, tau_a=0.0)
    required = fmu_requirements(path, speeds, exact, dt)
    derived = closed_form_distance(follow, lead, 0.8, 1.0, 8.0, 4.0, 0.0, 0.0)
    error = float(np.max(np.abs(derived - required)))
    checks.append(
        Check(
            "Vehicle FMU: derived formula equals the real model's requirement",
            error <= 1e-3,
            f"two {path.name} instances, no actuator lag, t_react 0.8 s, a_react 1, b_follow 8 > b_lead 4, "
            f"{follow.size} speed pairs 0..{v_top:g} m/s, gap sampled every {dt:g} s: max difference {error:.3g} m",
            {"max_error_m": error, "points": int(follow.size)},
        )
    )
    tau = 0.2
    lagged = FmuManoeuvre(t_command=0.6, a_react=0.0, b_follow=8.0, b_lead=8.0, tau_a=tau)
    required = fmu_requirements(path, speeds, lagged, dt)
    derived = closed_form_distance(follow, lead, 0.6 + tau, 0.0, 8.0, 8.0, 0.0, 0.0)
    margin = derived - required
    checks.append(
        Check(
            "Vehicle FMU: actuator lag covered by t_react = latency + tau_a",
            bool(margin.min() >= -1e-3),
            f"follower with tau_a = {tau:g} s commanded to brake at 0.6 s; the formula with t_react = "
            f"{0.6 + tau:g} s exceeds the real requirement by {margin.min():.3g}..{margin.max():.3g} m "
            f"(theory: b*tau_a^2/2 = {8.0 * tau**2 / 2:g} m while the follower moves)",
            {"min_margin_m": float(margin.min()), "max_margin_m": float(margin.max())},
        )
    )
    return checks


def verify(config: VerifyConfig | None = None) -> dict[str, Any]:
    """Run every check; returns the JSON-ready report (``passed`` is the verdict)."""
    config = config or VerifyConfig()
    rng = np.random.default_rng(config.seed)
    log.info("checking the derivation against the closed forms")
    checks = check_closed_form(config, rng)
    log.info("checking physical properties")
    checks += check_physics(config, rng)
    log.info("simulating worst-case manoeuvres on the %d x %d speed grid", config.speeds().size, config.speeds().size)
    sim_checks, findings, outcomes = check_simulation(config)
    simulator, pitfall = check_simulator(config, rng)
    checks += [simulator, *sim_checks]
    findings["semi-implicit Euler pitfall"] = pitfall
    if config.fmu is not None:
        log.info("cross-checking with %s", config.fmu)
        checks += check_fmu(config.fmu)
    else:
        findings["Vehicle FMU cross-check"] = {"skipped": "no Vehicle.fmu given (build it with `pomsrl fmus build`)"}
    return {
        "passed": all(c.passed for c in checks),
        "method": METHOD,
        "config": {
            "param_sets": {k: asdict(v) for k, v in config.param_sets.items()},
            "v_top": config.v_top,
            "grid_step": config.grid_step,
            "deltas": list(config.deltas),
            "samples": config.samples,
            "dt": config.dt,
            "seed": config.seed,
            "fmu": str(config.fmu) if config.fmu else None,
        },
        "checks": [asdict(c) for c in checks],
        "findings": findings,
        "_outcomes": outcomes,
    }
