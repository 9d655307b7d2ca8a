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
  constant-velocity prediction of :class:`MPCController` (``G_k = d_f + v_f t_k``) and the exact
  preview of the oracle (:mod:`pomsrl.carfollowing.oracle`).
- **Rear**: either the same kind of parameters (``gap_b = B_k + x_k``, speed ``W_k``), or the rear
  car's own driver model (:class:`RearIDM`, the RearDriver FMU's equations, its reaction time
  included) started from its true gap and speed, which makes the problem nonlinear in the commands.
- **Constraints**, each soft with a slack >= 0 priced far above anything the objective can gain,
  so that an infeasible start (already too close) still gives the least-bad command instead of an
  error: ``gap_k >= collision_margin`` ahead and behind (priced highest), ``gap_k - d_f_safe(v_k,
  V_k) >= safety_margin`` and ``gap_b_k - d_b_safe(w_k, v_k) >= safety_margin`` (the very CasADi
  expressions the monitor checks, :func:`pomsrl.carfollowing.safety.signal_function`), ``v_k >= 0``.
- **Objective**, one of two. *Tracking* (the MPC): squared deviation from the road's speed limit
  and a cheaper soft time gap ``gap_k >= min_gap + time_headway * v_k``. *Reward*
  (:class:`RewardObjective`, the oracle): the environment's following reward itself, per control
  step, ``R_v + R_h`` (``R_v = v / v_max - slope * max(0, v / v_max - 1)``; the headway penalty
  ``-clip(1 - (d_f / v) / T_h, 0, 1)`` written exactly as a slack ``p >= 0`` with
  ``d_f + T_h v p >= T_h v``, cost ``+p``). Both add the squared jerk ``(u_k - u_{k-1}) / h``.

**Bounded solve time.** IPOPT stops at ``max_iter`` iterations or ``max_wall_time`` seconds. A solve
that ends without success (:class:`SolveStats` counts them) uses the best of three plans by the
problem's own cost, with every slack at its least value: IPOPT's last iterate, the previous solution
shifted by one interval, and the caller's fallback command held over the horizon (the IDM's).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from pomsrl.carfollowing.controllers import CAR_ACTION_UNITS, IDMController, LaneKeeper
from pomsrl.carfollowing.defaults import ROAD_SPEED_LIMIT
from pomsrl.carfollowing.safety import SafeDistanceParams, signal_function

if TYPE_CHECKING:
    from pomsrl.carfollowing.env import CarFollowingEnv
    from pomsrl.carfollowing.rewards import Reward
    from pomsrl.cosim.master import CoSimulation


@dataclass(frozen=True)
class MPCSettings:
    """Horizon, weights and solver limits of the receding-horizon problem."""

    steps: int = 20
    """Intervals in the horizon: the first one control step long, the others ``step`` each."""
    step: float = 0.2
    """Length of every interval after the first (s); a multiple of the control step."""
    desired_speed: float = ROAD_SPEED_LIMIT
    """Speed tracked (m/s): the road's speed limit (tracking objective)."""
    time_headway: float = 1.5
    """Time gap kept to the front car (s): the following reward's headway (tracking objective)."""
    min_gap: float = 2.0
    """Gap kept at standstill, added to the time gap (m) (tracking objective)."""
    safety_margin: float = 0.5
    """Margin over d_f_safe and d_b_safe (m) the safety constraints ask for."""
    collision_margin: float = 0.3
    """Gap ahead and behind (m) below which the cars are taken to touch."""
    speed_weight: float = 1.0
    """Cost per (m/s)^2 of speed error and second (tracking objective)."""
    jerk_weight: float = 0.05
    """Cost per (m/s3)^2 of commanded jerk and second."""
    headway_weight: float = 30.0
    """Cost per metre (plus 10 % of it per metre squared) below the time gap (tracking objective)."""
    safety_weight: float = 1e3
    """Cost per metre (an exact L1 penalty, plus 1 % of it per metre squared) below d_f_safe, and per
    m/s of reversing."""
    rear_weight: float = 1e2
    """The same for d_b_safe, lower: squeezed between the two, the ego gives way at the rear (where
    the spec allows 2 s of violation and the other car brakes too), never at the front."""
    collision_weight: float = 1e4
    """The same for a gap below ``collision_margin`` ahead: a crash ends the episode."""
    rear_collision_weight: float = 0.0
    """The same behind; 0 (the MPC's): no such constraint, as a rear predicted at constant speed
    "crashes" into a braking ego whatever it does, while the real one brakes too."""
    max_iter: int = 100
    """IPOPT iterations per solve."""
    max_wall_time: float = 0.05
    """IPOPT's wall-clock limit per solve (s); an unfinished solve uses the fallback (module docstring)."""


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
    ``reaction_steps``: the FMU's ``t_reaction`` in control steps; the acceleration applied over step j is
    the IDM's of step j - reaction_steps (the steps before now come from :attr:`HorizonState.rear_history`).
    ``sees_step_end``: the rear steps after the ego (Gauss-Seidel order), so its IDM at step j reads the
    ego's position and speed at the end of step j.
    """

    v_desired: float
    time_headway: float
    min_gap: float
    a_accel: float
    b_comf: float
    b_max: float
    delta: float
    length_offset: float = 0.0
    reaction_steps: int = 0
    sees_step_end: bool = True

    def accel(self, gap: Any, v: Any, v_lead: Any) -> Any:
        """The IDM acceleration for the gap behind the ego ``gap`` (d_b), the rear's speed and the ego's
        (CasADi SX or floats)."""
        s = ca.fmax(gap + self.length_offset, 1e-3)
        star = self.min_gap + ca.fmax(
            0, v * self.time_headway + v * (v - v_lead) / (2 * math.sqrt(self.a_accel * self.b_comf))
        )
        a = self.a_accel * (1 - (ca.fmax(v, 0) / self.v_desired) ** self.delta - (star / s) ** 2)
        return ca.fmax(a, -self.b_max)


@dataclass(frozen=True)
class RewardObjective:
    """The following reward's speed and headway terms, the objective of the oracle's problem.

    Read from the environment's reward (:meth:`from_reward`), never retyped: ``v_max`` and
    ``time_headway`` are its fields, ``overspeed_slope`` (the drop of R_v per unit of v / v_max above
    1) is measured by calling it, and the model is checked against it on a grid of speeds and gaps.
    """

    v_max: float
    time_headway: float
    overspeed_slope: float

    def per_step(self, v: float, gap: float) -> float:
        """R_v + R_h of one step as this objective models it (for the check against the reward)."""
        ratio = v / self.v_max
        speed = ratio - self.overspeed_slope * max(0.0, ratio - 1.0)
        headway = -max(0.0, 1.0 - gap / (self.time_headway * v)) if v > 1e-6 else 0.0
        return speed + min(0.0, max(headway, -1.0))

    @classmethod
    def from_reward(cls, reward: Reward) -> RewardObjective | None:
        """The objective of ``reward``, or None where it is not the following reward this models."""
        v_max, time_headway = getattr(reward, "v_max", None), getattr(reward, "time_headway", None)
        if not isinstance(v_max, float | int) or not isinstance(time_headway, float | int):
            return None
        above = 1.05 * v_max
        slope = (reward(v_max, math.inf, 0.0, False) - reward(above, math.inf, 0.0, False)) / 0.05 + 1.0
        objective = cls(float(v_max), float(time_headway), slope)
        for v in (0.0, 3.0, 0.5 * v_max, v_max, 1.1 * v_max):
            for gap in (0.5, 5.0, 15.0, 40.0, 200.0):
                if abs(objective.per_step(v, gap) - reward(v, gap, 0.0, False)) > 1e-9:
                    return None
        return objective


@dataclass
class SolveStats:
    """Wall time of every solve (s), how many ended without IPOPT's success, and which plan those used."""

    times: list[float] = field(default_factory=list)
    unconverged: int = 0
    used: dict[str, int] = field(default_factory=lambda: {"iterate": 0, "shifted": 0, "fallback": 0})

    def merge(self, other: SolveStats) -> None:
        self.times += other.times
        self.unconverged += other.unconverged
        for key, count in other.used.items():
            self.used[key] = self.used.get(key, 0) + count

    def summary(self) -> dict[str, float]:
        times = np.array(self.times) if self.times else np.array([math.nan])
        return {
            "solves": float(len(self.times)),
            "solve_ms_median": float(np.median(times) * 1e3),
            "solve_ms_p95": float(np.percentile(times, 95) * 1e3),
            "solve_ms_max": float(times.max() * 1e3),
            "unconverged": float(self.unconverged),
            **{f"unconverged_used_{key}": float(count) for key, count in self.used.items()},
        }


@dataclass(frozen=True)
class HorizonState:
    """What one solve starts from: the ego's speed, acceleration and last command, and the predictions.

    ``front_gap[k]``/``front_speed[k]``: ``G_k`` and ``V_k`` at the end of interval k (see the
    module docstring). Rear: ``rear_gap``/``rear_speed`` per interval for a parametric rear, or
    their values now (length 1) for a :class:`RearIDM` rear, whose ``rear_history`` holds the IDM
    accelerations of the last ``reaction_steps`` steps, oldest first. ``fallback``: the command the
    caller would give without the optimiser (held over the horizon if a solve fails and it is best).
    """

    v: float
    a: float
    u_prev: float
    front_gap: np.ndarray
    front_speed: np.ndarray
    rear_gap: np.ndarray
    rear_speed: np.ndarray
    rear_history: np.ndarray = field(default_factory=lambda: np.zeros(0))
    fallback: float | None = None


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
        objective: RewardObjective | None = None,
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

        u = ca.SX.sym("u", n)
        v0, a0, u_prev = ca.SX.sym("v0"), ca.SX.sym("a0"), ca.SX.sym("u_prev")
        front_gap, front_speed = ca.SX.sym("G", n), ca.SX.sym("V", n)
        rear_size = 1 if rear is not None else n
        rear_gap, rear_speed = ca.SX.sym("B", rear_size), ca.SX.sym("W", rear_size)
        delay = rear.reaction_steps if rear is not None else 0
        history = ca.SX.sym("H", delay)
        self.delay = delay

        ends = _ego_and_rear(u, v0, a0, self.durations, dt, ego.tau_a, rear, rear_gap, rear_speed, history)
        # every constraint as (expression >= 0, linear price, quadratic share); each gets a slack
        soft: list[tuple[ca.SX, float, float]] = []
        base = ca.SX(0)  # the objective without the slacks
        headway: list[tuple[ca.SX, ca.SX]] = []  # reward objective: (gap, v) of each interval
        last = u_prev
        for k, (x, v, b, w) in enumerate(ends):
            h = float(self.durations[k])
            steps_k = h / dt  # control steps (reward samples) the interval stands for
            gap = front_gap[k] - x
            if rear is None:
                b, w = rear_gap[k] + x, rear_speed[k]
            soft += [  # (a constraint priced 0 is left out below)
                (gap - settings.collision_margin, settings.collision_weight, 0.01),
                (b - settings.collision_margin, settings.rear_collision_weight, 0.01),
                (gap - d_f_safe(v, front_speed[k]) - settings.safety_margin, settings.safety_weight, 0.01),
                (b - d_b_safe(w, v) - settings.safety_margin, settings.rear_weight, 0.01),
                (v, settings.safety_weight, 0.01),  # no reversing: the Vehicle FMU stops at v = 0
            ]
            if objective is None:
                soft.append(
                    (gap - settings.min_gap - settings.time_headway * ca.fmax(v, 0), settings.headway_weight, 0.1)
                )
                base += h * settings.speed_weight * (v - settings.desired_speed) ** 2
            else:
                ratio_v = v / objective.v_max
                base -= steps_k * ratio_v
                headway.append((gap, v))
            base += h * settings.jerk_weight * ((u[k] - last) / h) ** 2
            last = u[k]

        soft = [entry for entry in soft if entry[1] > 0]
        slacks = ca.SX.sym("s", len(soft))
        cost = base
        constraints = []
        plan_cost = base
        for index, (expression, price, share) in enumerate(soft):
            s = slacks[index]
            constraints.append(expression + s)
            cost += price * (s + share * s**2)
            least = ca.fmax(0, -expression)
            plan_cost += price * (least + share * least**2)
        extra = ca.SX.sym("e", 0)
        if objective is not None:  # the reward's overspeed and headway terms, exact, with slacks q, p >= 0
            q, p = ca.SX.sym("q", n), ca.SX.sym("p", n)
            extra = ca.vertcat(q, p)
            t_h = objective.time_headway
            for k, (gap, v) in enumerate(headway):
                steps_k = float(self.durations[k]) / dt
                constraints += [q[k] - v / objective.v_max + 1, gap + t_h * v * p[k] - t_h * v]
                cost += steps_k * (objective.overspeed_slope * q[k] + p[k])
                least_p = ca.fmin(1, ca.fmax(0, 1 - gap / ca.fmax(t_h * v, 1e-6)))
                least_q = ca.fmax(0, v / objective.v_max - 1)
                plan_cost += steps_k * (objective.overspeed_slope * least_q + least_p)
        decision = ca.vertcat(u, slacks, extra)
        parameters = ca.vertcat(v0, a0, u_prev, front_gap, front_speed, rear_gap, rear_speed, history)
        options: dict[str, Any] = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": settings.max_iter,
            "ipopt.max_wall_time": settings.max_wall_time,
            "ipopt.tol": 1e-6,
            "ipopt.acceptable_tol": 1e-4,
            "ipopt.warm_start_init_point": "yes",
            "ipopt.mu_strategy": "adaptive",
        }
        self._solver = ca.nlpsol(
            "mpc", "ipopt", {"x": decision, "p": parameters, "f": cost, "g": ca.vertcat(*constraints)}, options
        )
        self._plan_cost = ca.Function("plan_cost", [u, parameters], [plan_cost])
        self._n, self._size = n, int(decision.numel())
        self._lbx = np.concatenate([np.full(n, ego.accel_min), np.zeros(self._size - n)])
        self._ubx = np.concatenate([np.full(n, ego.accel_max), np.full(self._size - n, np.inf)])
        self._blocks = [(0, n, 1), (n, len(soft), len(soft) // n)]  # (start, length, entries per interval)
        if objective is not None:
            self._blocks += [(n + len(soft), n, 1), (2 * n + len(soft), n, 1)]  # q, p
        self._warm: dict[str, np.ndarray] | None = None
        self._last_plan: np.ndarray | None = None
        self.stats = SolveStats()

    def reset(self) -> None:
        """Forget the warm start (a new episode)."""
        self._warm = None
        self._last_plan = None

    def solve(self, state: HorizonState) -> float:
        """The command for the next control step (m/s2)."""
        n = self._n
        # standing still, a negative lag state moves nothing (the FMU holds v = 0): do not predict reversing
        a0 = max(state.a, 0.0) if state.v <= 1e-3 else state.a
        history = np.asarray(state.rear_history, dtype=np.float64)[-self.delay :] if self.delay else np.zeros(0)
        if len(history) < self.delay:  # the episode's first steps: the FMU applies its first value
            history = np.concatenate([np.full(self.delay - len(history), history[0] if len(history) else 0.0), history])
        p = np.concatenate(
            [
                [max(state.v, 0.0), a0, state.u_prev],
                state.front_gap,
                state.front_speed,
                state.rear_gap,
                state.rear_speed,
                history,
            ]
        )
        if self._warm is None:
            x0 = np.zeros(self._size)
            x0[:n] = np.clip(state.u_prev if state.fallback is None else state.fallback, *self._bounds)
            warm: dict[str, np.ndarray] = {"x0": x0}
        else:
            warm = self._warm
        started = time.perf_counter()
        result = self._solver(p=p, lbx=self._lbx, ubx=self._ubx, lbg=0.0, ubg=np.inf, **warm)
        self.stats.times.append(time.perf_counter() - started)
        solution = np.asarray(result["x"]).ravel()
        if not self._solver.stats()["success"]:
            self.stats.unconverged += 1
            self._warm = None  # the next solve starts cold
            plan = self._best_plan(solution[:n], state, p)
            self._last_plan = plan
            return float(plan[0])
        shifted = self._shift(solution)
        self._warm = {
            "x0": shifted,
            "lam_x0": np.asarray(result["lam_x"]).ravel(),
            "lam_g0": np.asarray(result["lam_g"]).ravel(),
        }
        self._last_plan = np.clip(solution[:n], *self._bounds)
        return float(self._last_plan[0])

    def _shift(self, solution: np.ndarray) -> np.ndarray:
        """The solution one control step on: the first interval (one step long) takes the second's
        values; every later interval moves by one step only, a fraction of its length, so it keeps its own."""
        shifted = solution.copy()
        for start, length, per in self._blocks:
            shifted[start : start + per] = solution[start + per : start + 2 * per] if length > per else 0.0
        return shifted

    @property
    def _bounds(self) -> tuple[float, float]:
        return self.ego.accel_min, self.ego.accel_max

    def _best_plan(self, iterate: np.ndarray, state: HorizonState, p: np.ndarray) -> np.ndarray:
        """The cheapest of IPOPT's last iterate, the previous plan shifted and the fallback held."""
        candidates = {"iterate": np.clip(iterate, *self._bounds)}
        if self._last_plan is not None:
            candidates["shifted"] = np.concatenate([self._last_plan[1:], self._last_plan[-1:]])
        if state.fallback is not None:
            candidates["fallback"] = np.full(self._n, float(np.clip(state.fallback, *self._bounds)))
        costs = {name: float(self._plan_cost(plan, p)) for name, plan in candidates.items()}
        best = min((cost, name) for name, cost in costs.items() if math.isfinite(cost))[1] if costs else "iterate"
        self.stats.used[best] += 1
        return candidates[best]


def _ego_and_rear(
    u: ca.SX,
    v0: ca.SX,
    a0: ca.SX,
    durations: np.ndarray,
    dt: float,
    tau: float,
    rear: RearIDM | None,
    rear_gap: ca.SX,
    rear_speed: ca.SX,
    history: ca.SX,
) -> list[tuple[ca.SX, ca.SX, ca.SX, ca.SX]]:
    """At the end of each interval: the ego's travel and speed, and a :class:`RearIDM` rear's gap and
    speed (None for a parametric rear), the rear simulated in control steps of ``dt``."""
    x, v, a = ca.SX(0), v0, a0
    b, w = rear_gap[0], rear_speed[0]  # IDM rear: the gap behind the ego and its speed, now
    computed: list[ca.SX] = []  # the rear's IDM acceleration of each step from now
    ends: list[tuple[ca.SX, ca.SX, ca.SX, ca.SX]] = []
    for k, h in enumerate(durations.tolist()):
        if rear is not None:
            for j in range(int(round(h / dt))):
                xs, vs, _ = _lagged(x, v, a, u[k], tau, j * dt)
                xe, ve, _ = _lagged(x, v, a, u[k], tau, (j + 1) * dt)
                if rear.sees_step_end:  # it steps after the ego: the ego's values at the step's end
                    computed.append(rear.accel(b + (xe - xs), w, ve))
                else:
                    computed.append(rear.accel(b, w, vs))
                step = len(computed) - 1 - rear.reaction_steps
                applied = computed[step] if step >= 0 else history[rear.reaction_steps + step]
                w_next = ca.fmax(0, w + applied * dt)
                b = b + (xe - xs) - 0.5 * (w + w_next) * dt
                w = w_next
        x, v, a = _lagged(x, v, a, u[k], tau, h)
        ends.append((x, v, b, w))
    return ends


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
    :class:`~pomsrl.carfollowing.controllers.IDMController` it reads only measured signals, and
    the IDM's command is its fallback where a solve does not finish.
    """

    required_signals: tuple[str, ...] = ("d_f", "d_b", "v", "v_f", "v_b", "a", "lat_offset", "psi")
    drives = CAR_ACTION_UNITS

    def __init__(self, problem: HorizonProblem, lane: LaneKeeper | None = None) -> None:
        self.problem, self.lane = problem, lane or LaneKeeper()
        self.fallback = IDMController()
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
            fallback=self.fallback.act(signals)["acceleration"],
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
