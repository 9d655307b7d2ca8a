"""The oracle: the environment's own reward optimised with perfect preview, an upper reference for every policy.

It reads the environment's *true* state (not the sensor), knows the episode's future and
maximises what the environment pays: the objective is the following reward itself
(:class:`~pomsrl.carfollowing.mpc.RewardObjective`, read from ``env.reward``: speed and headway
terms per control step; the lane term is the lane keeper's), with the safe distances and the
no-collision gaps as constraints priced far above any reward (the safe distances without the sensor's
disturbance bounds: the oracle reads the true state) (see :mod:`pomsrl.carfollowing.mpc`),
over a longer horizon than the MPC's (:data:`ORACLE_SETTINGS`).

- **Exogenous cars, exactly.** Every instance no connection or action drives (the front-side
  FrontDriver cars, any number of them) moves independently of the ego, so :class:`Preview`
  simulates those instances alone, from the episode's own start values (the environment's
  ``sim.start_values(episode_seed)``), over the episode plus one horizon. The gap ahead is the
  scenario's own ``d_f_true`` expression evaluated on their simulated outputs; the leader's speed
  is the expression the scenario feeds the sensor's ``v_f_true`` input with.
- **The rear car's driver model.** A RearDriver FMU following the ego (its ``x_lead`` wired from
  the ego's ``x``) is predicted by its IDM equations and parameters (:class:`~pomsrl.carfollowing.mpc.RearIDM`),
  started from its true gap and speed, reaction time included: the rear applies over step j the
  IDM acceleration of step j - t_reaction / dt, and the oracle, which knows the past, feeds the
  delay line with the accelerations the FMU computed at the episode's recorded steps (from the
  positions and speeds it read, the ego's at the step's end as the Gauss-Seidel master gives them).
  Without one the rear is predicted at constant speed.

Limits (checked, or documented): ``d_f_true`` must fall by exactly 1 m per metre the ego moves
(true of ``leader.x - leader.length - ego.x`` and of a min/max over such terms, e.g. over several
in-lane leaders), which the oracle checks at each episode start; the RearDriver's sub-steps are
predicted in control steps (its acceleration held over each); the preview uses the episode's
seed-drawn start values, not start-value overrides given to ``reset``; a reward other than the
following one is not modelled (the oracle then tracks the speed limit as the MPC does).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pomsrl.carfollowing.controllers import IDMController, LaneKeeper
from pomsrl.carfollowing.mpc import (
    HorizonProblem,
    HorizonState,
    MPCSettings,
    RearIDM,
    RewardObjective,
    SolveStats,
    ego_model,
    start_value,
)
from pomsrl.cosim.errors import ScenarioError
from pomsrl.cosim.expressions import Expression, VariableRef, compile_tuple
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.scenario import scenario_from_dict

logger = logging.getLogger(__name__)

if TYPE_CHECKING:
    from pomsrl.carfollowing.env import CarFollowingEnv

ORACLE_SETTINGS = MPCSettings(
    steps=25,
    step=0.3,
    jerk_weight=0.002,
    rear_weight=0.0,
    rear_collision_weight=1e4,
    max_iter=200,
    max_wall_time=0.25,
)
"""The oracle's horizon (0.1 s + 24 x 0.3 s = 7.3 s: a stop from 15 m/s at the 3-4 m/s2 a slow-braking
rear car allows, plus its reaction time), a small jerk regulariser beside the reward (~1 per step),
the rear car's collision priced like the front's (its model is exact), and no price on d_b_safe: the
reward does not pay for it, and priced (measured on ``tailgater``, 3 episodes, where the rear car's own
gap violates it whatever the ego does) it bought fractions of a metre with return (0.3 per metre and
interval: 131 against 158) by brake-checking the rear car, and with d_b_safe's rear speed a decision
variable IPOPT stopped at its iteration limit on 2 solves in 3. On ``car_following`` the oracle keeps
it all the same (no violating episode)."""

_IDM_PARAMETERS = ("v_desired", "time_headway", "min_gap", "a_accel", "b_comf", "b_max", "delta")


def exogenous_instances(env: CarFollowingEnv) -> list[str]:
    """Instances with no input driven by a connection or an action: their future ignores the ego."""
    driven = {connection.target.instance for connection in env.scenario.connections}
    driven |= {target.target.instance for action in env.scenario.actions.values() for target in action.targets}
    return [name for name in env.scenario.instances if name not in driven]


class _Evaluator:
    """One scenario expression as a function of a mapping ``instance.variable -> value``."""

    def __init__(self, expression: Expression) -> None:
        self.text = expression.text
        self.references = tuple(dict.fromkeys(expression.references))
        slots = {reference: index for index, reference in enumerate(self.references)}
        self._function = compile_tuple([expression.source(slots)], expression.text)

    def __call__(self, values: Mapping[VariableRef, float]) -> float:
        return self._function([values[reference] for reference in self.references])[0]


class Preview:
    """The exogenous instances of ``env``'s scenario simulated alone, for one episode at a time."""

    def __init__(self, env: CarFollowingEnv, references: Sequence[VariableRef], extra_steps: int) -> None:
        scenario = env.scenario
        self.instances = exogenous_instances(env)
        self.references = [ref for ref in dict.fromkeys(references) if ref.instance in self.instances]
        raw = scenario.raw
        table = {
            "simulation": {"dt": scenario.dt, "stop_time": scenario.dt * (scenario.steps + extra_steps)},
            "instances": {name: raw["instances"][name] for name in self.instances},
            "signals": {f"s{index}": str(ref) for index, ref in enumerate(self.references)} or {"s0": "0.0"},
        }
        base = scenario.path.parent if scenario.path else Path.cwd()  # where its relative FMU paths point
        self.sim = CoSimulation(scenario_from_dict(table, base_dir=base, name=f"{scenario.name}-preview"))
        self.steps = scenario.steps + extra_steps
        self.values = np.zeros((0, len(self.references)))

    def run(self, start_values: Mapping[str, Mapping[str, Any]]) -> None:
        """Simulate the episode whose start values (by instance) are ``start_values``."""
        overrides = {f"{name}.{key}": value for name in self.instances for key, value in start_values[name].items()}
        rows = [self.sim.reset(None, overrides)]
        rows += [self.sim.step([]) for _ in range(self.steps)]
        self.values = np.array(rows, dtype=np.float64)[:, : len(self.references)]

    def at(self, step: int) -> dict[VariableRef, float]:
        row = self.values[min(step, len(self.values) - 1)]
        return dict(zip(self.references, row.tolist()))

    def close(self) -> None:
        self.sim.close()


@dataclass
class _Rear:
    instance: str
    model: RearIDM | None


class Oracle:
    """Perfect-preview receding-horizon control of one environment (see the module docstring)."""

    def __init__(self, env: CarFollowingEnv, settings: MPCSettings | None = None) -> None:
        self.env = env
        scenario = env.scenario
        settings = settings or ORACLE_SETTINGS
        self.ego = scenario.actions["acceleration"].targets[0].target.instance
        self.ego_x = VariableRef(self.ego, "x")
        self.gap = _Evaluator(_signal(env, "d_f_true"))
        self.rear_gap_signal = "d_b_true"
        _signal(env, self.rear_gap_signal)
        self.leader_speed = _connection_into(env, "v_f_true")
        self.rear = self._rear()
        self.objective = RewardObjective.from_reward(env.reward)
        if self.objective is None:
            logger.warning(
                "oracle: the reward %r is not the following reward; the oracle tracks the speed limit instead",
                env.reward,
            )
        references = [*self.gap.references, *(self.leader_speed.references if self.leader_speed else ())]
        # on the true state the sensor's disturbance bounds do not apply: the safe distances without them
        exact = dataclasses.replace(env.safe_distance_params, eps_v=0.0, eps_d=0.0)
        self.problem = HorizonProblem(
            settings,
            ego_model(env),
            exact,
            scenario.dt,
            self.rear.model,
            env.config.safe_distance,
            self.objective,
        )
        self.preview = Preview(env, references, int(self.problem.offsets[-1]) + 1)
        self.rear_speed = _connection_into(env, "v_b_true") if self.rear.model is None else None
        self.lane = LaneKeeper()
        self.fallback = IDMController()
        self.u_prev = 0.0
        self._ego_length = start_value(env.sim, self.ego, "length")
        self._rear_seen: list[tuple[float, float, float]] = []  # the rear's x, v and d_b at each step so far
        self._rear_computed: list[float] = []  # the rear's IDM acceleration of each finished step

    def _rear(self) -> _Rear:
        """The RearDriver instance that follows the ego, with its IDM; else a constant-speed rear."""
        sim, scenario = self.env.sim, self.env.scenario
        for connection in scenario.connections:
            if connection.target.variable == "x_lead" and connection.source.single_reference == self.ego_x:
                name = connection.target.instance
                if scenario.instances[name].fmu.stem != "RearDriver":
                    continue
                values = {key: start_value(sim, name, key) for key in _IDM_PARAMETERS}
                offset = start_value(sim, self.ego, "length") - start_value(sim, name, "length_lead")
                reaction = int(round(start_value(sim, name, "t_reaction") / scenario.dt))
                after_ego = scenario.order == "gauss-seidel" and sim.order.index(self.ego) < sim.order.index(name)
                model = RearIDM(**values, length_offset=offset, reaction_steps=reaction, sees_step_end=after_ego)
                return _Rear(name, model)
        return _Rear("", None)

    def start(self) -> None:
        """A new episode: simulate its exogenous cars, forget the warm start and the rear's past."""
        env = self.env
        self.preview.run(env.sim.start_values(env.episode_seed))
        self.problem.reset()
        self.u_prev = 0.0
        self._rear_seen, self._rear_computed = [], []
        values = self._values(0)
        values[self.ego_x] = 0.0
        at_zero = self.gap(values)
        values[self.ego_x] = 1.0
        slope = self.gap(values) - at_zero
        if abs(slope + 1.0) > 1e-9:
            raise ScenarioError(
                f"oracle: d_f_true = {self.gap.text!r} changes by {slope:g} m per metre of {self.ego_x}; the oracle's "
                "preview needs a gap that falls by exactly 1 m per metre the ego moves (leader.x - ... - ego.x, or a "
                "min/max of such terms)"
            )

    def _values(self, step: int) -> dict[VariableRef, float]:
        """Every variable the expressions read: exogenous ones from the preview at ``step``, the others now."""
        values = self.preview.at(step)
        sim = self.env.sim
        for evaluator in (self.gap, self.leader_speed, self.rear_speed):
            for ref in evaluator.references if evaluator else ():
                if ref not in values:
                    values[ref] = sim.read(str(ref))
        return values

    def _rear_history(self, d_b: float, w: float, v: float) -> np.ndarray:
        """The rear's IDM accelerations of the steps so far, oldest first, given its gap ``d_b`` and
        speed ``w`` and the ego's speed ``v`` now: the FMU computed step k's at the step's start from its
        own position and speed then and (Gauss-Seidel) the ego's at the step's end."""
        model = self.rear.model
        if model is None or not model.reaction_steps:
            return np.zeros(0)
        sim = self.env.sim
        x_rear, x_ego = sim.read(f"{self.rear.instance}.x"), sim.read(str(self.ego_x))
        if self._rear_seen:
            x_before, w_before, d_before = self._rear_seen[-1]
            gap = x_ego - self._ego_length - x_before if model.sees_step_end else d_before
            a = float(model.accel(gap, w_before, v))
            self._rear_computed.append(0.0 if w_before <= 0.0 and a < 0.0 else a)
        self._rear_seen.append((x_rear, w, d_b))
        if self._rear_computed:
            return np.array(self._rear_computed[-model.reaction_steps :])
        return np.array([float(model.accel(d_b, w, v))])  # the first step: what the FMU applies until t_reaction

    def act(self) -> dict[str, float]:
        env, sim, problem = self.env, self.env.sim, self.problem
        now = sim.step_index
        x_now = sim.read(str(self.ego_x))
        n = len(problem.offsets)
        front_gap, front_speed = np.empty(n), np.empty(n)
        for k, offset in enumerate(problem.offsets.tolist()):
            values = self._values(now + offset)
            values[self.ego_x] = 0.0
            front_gap[k] = self.gap(values) - x_now
            if self.leader_speed is not None:
                front_speed[k] = self.leader_speed(values)
        if self.leader_speed is None:  # the leader's speed from the previewed gap's change
            front_speed = np.gradient(front_gap, problem.times)
        signals = env.signals
        rear_now = signals[self.rear_gap_signal]
        v = sim.read(f"{self.ego}.v")
        history = np.zeros(0)
        if self.rear.model is not None:
            w = sim.read(f"{self.rear.instance}.v")
            rear_gap, rear_speed = np.array([rear_now]), np.array([w])
            history = self._rear_history(rear_now, w, v)
        else:
            w = self.rear_speed(self._values(now)) if self.rear_speed else signals["v_b"]
            rear_gap, rear_speed = rear_now - w * problem.times, np.full(n, w)
        state = HorizonState(
            v=v,
            a=sim.read(f"{self.ego}.a"),
            u_prev=self.u_prev,
            front_gap=front_gap,
            front_speed=front_speed,
            rear_gap=rear_gap,
            rear_speed=rear_speed,
            rear_history=history,
            fallback=self.fallback.act(signals)["acceleration"],
        )
        self.u_prev = problem.solve(state)
        return {"acceleration": self.u_prev, "steering": self.lane.steer(signals)}

    @property
    def stats(self) -> SolveStats:
        return self.problem.stats

    def close(self) -> None:
        self.preview.close()


def _signal(env: CarFollowingEnv, name: str) -> Expression:
    if name not in env.scenario.signals:
        raise ScenarioError(
            f"oracle: scenario {env.scenario.name} defines no signal {name!r} in [signals]; the oracle reads the true "
            "gaps d_f_true and d_b_true"
        )
    return env.scenario.signals[name]


def _connection_into(env: CarFollowingEnv, variable: str) -> _Evaluator | None:
    """The expression a connection feeds into an input called ``variable`` (the sensor's true value)."""
    for connection in env.scenario.connections:
        if connection.target.variable == variable:
            return _Evaluator(connection.source)
    return None
