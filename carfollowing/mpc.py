"""Receding-horizon control of the ego's acceleration with the spec's safe distances as constraints.

One optimisation per control step (CasADi ``nlpsol`` with IPOPT, warm-started from the previous
step's shifted solution). The horizon has ``steps`` intervals: the first one control step long
(``dt``, so the constraint the monitor checks next is the first one), the others ``step``
seconds each.

- **Ego**: the Vehicle FMU's own longitudinal model, a double integrator behind the first-order
  acceleration lag ``tau_a`` (``a' = (u - a) / tau_a``), discretised exactly for a command ``u``
  held over each interval; ``u`` is bounded by the scenario's acceleration range.
- **Front**: the gap at the end of interval k is ``G_k - x_k`` (``x_k`` the ego's travel from
  now) and the leader's speed ``V_k``; both are parameters, so the same problem serves the
  constant-velocity prediction of :class:`~pomsrl.carfollowing.controllers.MPCController`
  (``G_k = d_f + v_f t_k``) and the exact preview of the oracle (:mod:`pomsrl.carfollowing.oracle`).
- **Rear**: either the same kind of parameters (``gap_b = B_k + x_k``, speed ``W_k``), or the rear
  car's own driver model (:class:`RearIDM`, the RearDriver FMU's equations) started from its true
  gap and speed, which makes the problem nonlinear in the commands.
- **Constraints**, each soft with a slack >= 0 priced far above any tracking cost, so that an
  infeasible start (already too close) still gives the least-bad command instead of an error:
  ``gap_k - d_f_safe(v_k, V_k) >= margin`` and ``gap_b_k - d_b_safe(w_k, v_k) >= margin``,
  where ``d_f_safe`` and ``d_b_safe`` are the very CasADi expressions the monitor checks
  (:func:`pomsrl.carfollowing.safety.signal_function`); plus a cheaper time-gap constraint
  ``gap_k >= min_gap + time_headway * v_k`` (the following reward's headway term).
- **Cost**: squared deviation from the road's speed limit, squared jerk ``(u_k - u_{k-1}) / h``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from pomsrl.carfollowing.controllers import CAR_ACTION_UNITS, LaneKeeper
from pomsrl.carfollowing.defaults import ROAD_SPEED_LIMIT
from pomsrl.carfollowing.safety import SafeDistanceParams, signal_function

if TYPE_CHECKING:
    from pomsrl.carfollowing.env import CarFollowingEnv
    from pomsrl.cosim.master import CoSimulation


@dataclass(frozen=True)
class MPCSettings:
    """Horizon, weights and solver limits of the receding-horizon problem."""

    steps: int = 20
    """Intervals in the horizon: the first one control step long, the others ``step`` each."""
    step: float = 0.2
    """Length of every interval after the first (s); a multiple of the control step."""
    desired_speed: float = ROAD_SPEED_LIMIT
    """Speed tracked (m/s): the road's speed limit."""
    time_headway: float = 1.5
    """Time gap kept to the front car (s): the following reward's headway."""
    min_gap: float = 2.0
    """Gap kept at standstill, added to the time gap (m)."""
    safety_margin: float = 0.5
    """Margin over d_f_safe and d_b_safe (m) the safety constraints ask for."""
    speed_weight: float = 1.0
    """Cost per (m/s)^2 of speed error and second."""
    jerk_weight: float = 0.05
    """Cost per (m/s3)^2 of commanded jerk and second."""
    headway_weight: float = 30.0
    """Cost per metre (plus 10 % of it per metre squared) below the time gap."""
    safety_weight: float = 1e3
    """Cost per metre (an exact L1 penalty, plus 1 % of it per metre squared) below a safe distance."""
    rear_weight: float = 1e2
    """The same for d_b_safe, lower: squeezed between the two, the ego gives way at the rear (where
    the spec allows 2 s of violation and the other car brakes too), never at the front."""
    max_iter: int = 60
    """IPOPT iterations per solve; the last iterate is used if it stops there."""


@dataclass(frozen=True)
class EgoModel:
    """The ego's longitudinal model: the Vehicle FMU's lag and the command range."""

    tau_a: float
    accel_min: float
    accel_max: float


@dataclass(frozen=True)
class RearIDM:
    """The RearDriver FMU's Intelligent Driver Model (fmus/RearDriver/model.c) following the ego.

    ``length_offset`` = ego length - the rear's ``length_lead``: the IDM's gap is ``d_b + length_offset``.
    """

    v_desired: float
    time_headway: float
    min_gap: float
    a_accel: float
    b_comf: float
    b_max: float
    delta: float
    length_offset: float = 0.0

    def accel(self, gap: ca.SX, v: ca.SX, v_lead: ca.SX) -> ca.SX:
        s = ca.fmax(gap + self.length_offset, 1e-3)
        star = self.min_gap + ca.fmax(
            0, v * self.time_headway + v * (v - v_lead) / (2 * math.sqrt(self.a_accel * self.b_comf))
        )
        a = self.a_accel * (1 - (ca.fmax(v, 0) / self.v_desired) ** self.delta - (star / s) ** 2)
        return ca.fmax(a, -self.b_max)


@dataclass
class SolveStats:
    """Wall time of every solve (s) and how many ended without IPOPT's success status."""

    times: list[float] = field(default_factory=list)
    unconverged: int = 0

    def summary(self) -> dict[str, float]:
        times = np.array(self.times) if self.times else np.array([math.nan])
        return {
            "solves": float(len(self.times)),
            "solve_ms_median": float(np.median(times) * 1e3),
            "solve_ms_p95": float(np.percentile(times, 95) * 1e3),
            "solve_ms_max": float(times.max() * 1e3),
            "unconverged": float(self.unconverged),
        }


@dataclass(frozen=True)
class HorizonState:
    """What one solve starts from: the ego's speed, acceleration and last command, and the predictions.

    ``front_gap[k]``/``front_speed[k]``: ``G_k`` and ``V_k`` at the end of interval k (see the
    module docstring). Rear: ``rear_gap``/``rear_speed`` per interval for a parametric rear, or
    their values now (length 1) for a :class:`RearIDM` rear.
    """

    v: float
    a: float
    u_prev: float
    front_gap: np.ndarray
    front_speed: np.ndarray
    rear_gap: np.ndarray
    rear_speed: np.ndarray


class HorizonProblem:
    """The NLP of one receding-horizon step, built once; :meth:`solve` per control step."""

    def __init__(
        self,
        settings: MPCSettings,
        ego: EgoModel,
        limits: SafeDistanceParams,
        dt: float,
        rear: RearIDM | None = None,
        variant: str = "derived",
    ) -> None:
        ratio = settings.step / dt
        if settings.steps < 1 or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"MPC horizon: steps={settings.steps} must be >= 1 and step={settings.step} a multiple of dt={dt}"
            )
        self.settings, self.ego, self.rear, self.dt = settings, ego, rear, dt
        n = settings.steps
        self.durations = np.array([dt] + [settings.step] * (n - 1))
        self.times = np.cumsum(self.durations)
        """End time of each interval, from now (s)."""
        self.offsets = np.rint(self.times / dt).astype(int)
        """End of each interval in control steps from now."""
        d_f_safe = signal_function(limits, "d_f_safe", variant)
        d_b_safe = signal_function(limits, "d_b_safe", variant)

        u, s_f, s_h, s_b, s_v = (ca.SX.sym(name, n) for name in ("u", "s_f", "s_h", "s_b", "s_v"))
        v0, a0, u_prev = ca.SX.sym("v0"), ca.SX.sym("a0"), ca.SX.sym("u_prev")
        front_gap, front_speed = ca.SX.sym("G", n), ca.SX.sym("V", n)
        rear_size = 1 if rear is not None else n
        rear_gap, rear_speed = ca.SX.sym("B", rear_size), ca.SX.sym("W", rear_size)

        x, v, a = ca.SX(0), v0, a0
        w, b = rear_speed[0], rear_gap[0]  # IDM rear: its speed and the gap behind the ego, now
        cost, constraints, last = ca.SX(0), [], u_prev
        for k in range(n):
            h = float(self.durations[k])
            if rear is not None:  # the rear car in dt sub-steps, the ego's motion exact at each
                substeps = int(round(h / dt))
                for j in range(substeps):
                    xs, vs, _ = _lagged(x, v, a, u[k], ego.tau_a, j * dt)
                    xe, ve, _ = _lagged(x, v, a, u[k], ego.tau_a, (j + 1) * dt)
                    acc = rear.accel(b, w, vs)
                    w_next = ca.fmax(0, w + acc * dt)
                    b = b + (xe - xs) - 0.5 * (w + w_next) * dt
                    w = w_next
            x, v, a = _lagged(x, v, a, u[k], ego.tau_a, h)
            gap = front_gap[k] - x
            if rear is None:
                b, w = rear_gap[k] + x, rear_speed[k]
            constraints += [
                gap - d_f_safe(v, front_speed[k]) - settings.safety_margin + s_f[k],
                gap - settings.min_gap - settings.time_headway * ca.fmax(v, 0) + s_h[k],
                b - d_b_safe(w, v) - settings.safety_margin + s_b[k],
                v + s_v[k],  # no reversing: the Vehicle FMU stops at v = 0
            ]
            cost += h * settings.speed_weight * (v - settings.desired_speed) ** 2
            cost += h * settings.jerk_weight * ((u[k] - last) / h) ** 2
            cost += settings.headway_weight * (s_h[k] + 0.1 * s_h[k] ** 2)
            cost += settings.safety_weight * (s_f[k] + s_v[k] + 0.01 * (s_f[k] ** 2 + s_v[k] ** 2))
            cost += settings.rear_weight * (s_b[k] + 0.01 * s_b[k] ** 2)
            last = u[k]
        decision = ca.vertcat(u, s_f, s_h, s_b, s_v)
        parameters = ca.vertcat(v0, a0, u_prev, front_gap, front_speed, rear_gap, rear_speed)
        options: dict[str, Any] = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": settings.max_iter,
            "ipopt.tol": 1e-6,
            "ipopt.acceptable_tol": 1e-4,
            "ipopt.warm_start_init_point": "yes",
            "ipopt.mu_strategy": "adaptive",
        }
        self._solver = ca.nlpsol(
            "mpc", "ipopt", {"x": decision, "p": parameters, "f": cost, "g": ca.vertcat(*constraints)}, options
        )
        self._lbx = np.concatenate([np.full(n, ego.accel_min), np.zeros(4 * n)])
        self._ubx = np.concatenate([np.full(n, ego.accel_max), np.full(4 * n, np.inf)])
        self._n = n
        self._warm: dict[str, np.ndarray] | None = None
        self.stats = SolveStats()

    def reset(self) -> None:
        """Forget the warm start (a new episode)."""
        self._warm = None

    def solve(self, state: HorizonState) -> float:
        """The command for the next control step (m/s2)."""
        n = self._n
        # standing still, a negative lag state moves nothing (the FMU holds v = 0): do not predict reversing
        a0 = max(state.a, 0.0) if state.v <= 1e-3 else state.a
        p = np.concatenate(
            [
                [max(state.v, 0.0), a0, state.u_prev],
                state.front_gap,
                state.front_speed,
                state.rear_gap,
                state.rear_speed,
            ]
        )
        if self._warm is None:
            x0 = np.concatenate(
                [np.full(n, np.clip(state.u_prev, self.ego.accel_min, self.ego.accel_max)), np.zeros(4 * n)]
            )
            warm: dict[str, np.ndarray] = {"x0": x0}
        else:
            warm = self._warm
        started = time.perf_counter()
        result = self._solver(p=p, lbx=self._lbx, ubx=self._ubx, lbg=0.0, ubg=np.inf, **warm)
        self.stats.times.append(time.perf_counter() - started)
        solution = np.asarray(result["x"]).ravel()
        if not self._solver.stats()["success"]:  # use the last iterate, start the next solve cold
            self.stats.unconverged += 1
            self._warm = None
            return float(np.clip(solution[0], self.ego.accel_min, self.ego.accel_max))
        shifted = solution.copy()
        for block in range(5):  # shift each block by one interval, repeat the last
            part = solution[block * n : (block + 1) * n]
            shifted[block * n : (block + 1) * n] = np.concatenate([part[1:], part[-1:]])
        self._warm = {
            "x0": shifted,
            "lam_x0": np.asarray(result["lam_x"]).ravel(),
            "lam_g0": np.asarray(result["lam_g"]).ravel(),
        }
        return float(np.clip(solution[0], self.ego.accel_min, self.ego.accel_max))


def _lagged(x: ca.SX, v: ca.SX, a: ca.SX, u: ca.SX, tau: float, t: float) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Travel, speed and acceleration after ``t`` with ``a' = (u - a) / tau``, ``v' = a`` (the Vehicle FMU's
    exact solution, without its stop at v = 0)."""
    if t == 0:
        return x, v, a
    if tau <= 0:
        return x + v * t + 0.5 * u * t * t, v + u * t, u
    e = math.expm1(-t / tau)
    c = a - u
    return x + v * t + 0.5 * u * t * t + c * tau * (t + tau * e), v + u * t - c * tau * e, u + c * (1 + e)


def start_value(sim: CoSimulation, instance: str, variable: str) -> float:
    """A parameter's start value: the scenario's, else the FMU's default."""
    given = sim.scenario.instances[instance].parameters.get(variable)
    if given is not None:
        return float(given)
    return float(sim.instances[instance].variable(variable, where=f"MPC model of {instance}").start)


def ego_model(env: CarFollowingEnv) -> EgoModel:
    """The ego's lag and command range: the instance the ``acceleration`` action drives (a Vehicle FMU)."""
    action = env.scenario.actions["acceleration"]
    instance = action.targets[0].target.instance
    return EgoModel(start_value(env.sim, instance, "tau_a"), action.low, action.high)


class MPCController:
    """Receding-horizon acceleration on the measured signals, plus lane keeping.

    Predicts the front and rear cars at their measured speeds (constant velocity) and keeps
    ``d_f > d_f_safe`` and ``d_b > d_b_safe`` over the horizon (:class:`HorizonProblem`). Like
    :class:`~pomsrl.carfollowing.controllers.IDMController` it reads only measured signals.
    """

    required_signals: tuple[str, ...] = ("d_f", "d_b", "v", "v_f", "v_b", "a", "lat_offset", "psi")
    drives = CAR_ACTION_UNITS

    def __init__(self, problem: HorizonProblem, lane: LaneKeeper | None = None) -> None:
        self.problem, self.lane = problem, lane or LaneKeeper()
        self.u_prev = 0.0

    def reset(self) -> None:
        self.problem.reset()
        self.u_prev = 0.0

    def act(self, signals: Mapping[str, float]) -> dict[str, float]:
        times = self.problem.times
        n = len(times)
        state = HorizonState(
            v=signals["v"],
            a=signals["a"],
            u_prev=self.u_prev,
            front_gap=signals["d_f"] + signals["v_f"] * times,
            front_speed=np.full(n, signals["v_f"]),
            rear_gap=signals["d_b"] - signals["v_b"] * times,
            rear_speed=np.full(n, signals["v_b"]),
        )
        self.u_prev = self.problem.solve(state)
        return {"acceleration": self.u_prev, "steering": self.lane.steer(signals)}


def make_mpc(env: CarFollowingEnv, settings: MPCSettings | None = None) -> MPCController:
    """The MPC baseline for ``env``'s scenario, limits and safe-distance variant."""
    problem = HorizonProblem(
        settings or MPCSettings(),
        ego_model(env),
        env.safe_distance_params,
        env.scenario.dt,
        None,
        env.config.safe_distance,
    )
    return MPCController(problem)
