"""``pomsrl/Task-v0``: any task file as a Gymnasium environment, its spec monitored every step.

``gymnasium.make("pomsrl/Task-v0", task="cartpole")`` (a shipped name or a path) loads the task
(:mod:`pomsrl.tasks.task`), co-simulates its scenario's FMUs and runs the online monitor of its
spec on the signals of every step, in this process (:class:`~pomsrl.tasks.backends.InProcessBackend`)
or, with a ``zenoh`` table, in the cosim and monitor processes (:class:`~pomsrl.tasks.remote.RemoteBackend`).
One ``step(action)``: the action in [-1, 1]^n is mapped onto the scenario's action ranges, the
co-simulation advances one communication step, and the env returns

- the observation: each ``[observation]`` signal divided by its scale, clipped to [-10, 10];
- the reward: the sum of the task's weighted terms on the new signals, plus ``on_termination``
  on the step a termination condition ends the episode;
- ``terminated`` when a condition of the scenario or the task is <= 0 (named in
  ``info["terminated_by"]``), ``truncated`` at ``max_steps`` or the scenario's stop time;
- ``info["rho"]``, the spec's robustness, and ``info["signals"]``, name -> value of the step.

The learners of :mod:`pomsrl.agents` read rho from info and the spec's horizon from
:attr:`TaskEnv.spec_horizon_steps` (the h-history), so every algorithm trains on any task.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from pomsrl.cosim.expressions import VariableRef, compile_tuple, parse_expression
from pomsrl.fmus import ensure_built
from pomsrl.monitor.derived import as_derived
from pomsrl.monitor.resolve import Derived
from pomsrl.tasks.backends import InProcessBackend, SimulationBackend, StepFailure, step_action
from pomsrl.tasks.task import Task, TaskError, load_task

OBSERVATION_CLIP = 10.0
"""Bound of every observation entry after scaling (a signal far outside its scale saturates)."""


def compile_over_signals(
    texts: Sequence[str], signals: Sequence[str], name: str
) -> Callable[[Sequence[float]], tuple[float, ...]]:
    """``f(values) -> tuple``: the expressions (bare signal names) on one step's signal values."""
    slots = {VariableRef("signal", signal): index for index, signal in enumerate(signals)}
    sources = [
        parse_expression(text, where=name, names=signals, names_instance="signal").source(slots) for text in texts
    ]
    return compile_tuple(sources or ["0.0"], name)


class TaskEnv(gym.Env):
    """Gymnasium environment ``pomsrl/Task-v0`` (see the module docstring).

    :param task: a shipped task's name, a task file, or a loaded :class:`~pomsrl.tasks.task.Task`.
    :param zenoh: empty: co-simulation and monitor in this process; else the fields of
        :class:`~pomsrl.tasks.remote.RemoteConfig` (run, connect, ...): the steps go over Zenoh to
        ``pomsrl cosim serve SCENARIO`` and ``pomsrl monitor serve --task TASK`` (docs/tasks.md).
    """

    metadata = {"render_modes": []}

    def __init__(self, task: str | Path | Task = "cartpole", zenoh: Mapping[str, Any] | None = None) -> None:
        from pomsrl.monitor import expression_signal, parse

        self.task = task if isinstance(task, Task) else load_task(task)
        self.scenario = self.task.load_scenario()
        ensure_built(instance.fmu for instance in self.scenario.instances.values())
        self.formula = parse(self.task.spec)
        self.derived_signals: list[Derived] = [expression_signal(text) for text in self.task.derived]
        self.derived_signals += self.task.provided_signals()
        """The spec's derived signals (for offline checks of recorded episodes, e.g. ``--clauses``)."""
        self.spec_horizon_steps = self.formula.horizon_steps(self.scenario.dt)
        """The spec's horizon in steps: a learner's h-history holds this many past states + 1."""
        self.backend = self._make_backend(dict(zenoh or {}))
        names = self.backend.signal_names
        self.signal_names = names
        self._observed = np.array([names.index(signal) for signal, _ in self.task.observation])
        self._scales = np.array([scale for _, scale in self.task.observation])
        self._terms = compile_over_signals([t.expression for t in self.task.reward], names, "reward")
        self._weights = np.array([t.weight for t in self.task.reward])
        self._ends = compile_over_signals(list(self.task.termination.values()), names, "termination")
        self._end_names = tuple(self.task.termination)
        self._actions = [self.scenario.actions[name] for name in self.backend.action_names]
        self.max_steps = self.task.max_steps or self.scenario.steps
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(len(self._actions),), dtype=np.float32)
        self.observation_space = gym.spaces.Box(
            -OBSERVATION_CLIP, OBSERVATION_CLIP, shape=(len(self._observed),), dtype=np.float32
        )
        self.episode_seed: int | None = None
        self._observation = np.zeros(len(self._observed), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode; with ``seed`` it is reproducible (the scenario's random start values)."""
        super().reset(seed=seed)
        self.episode_seed = int(self.np_random.integers(0, 2**31 - 1)) if seed is None else int(seed)
        outcome = self.backend.reset(self.episode_seed, (options or {}).get("start_values"))
        self._observation = self._observe(outcome.signals)
        info = {"rho": outcome.rho, "sat": outcome.rho >= 0.0, "episode_seed": self.episode_seed}
        return self._observation, {**info, "signals": dict(zip(self.signal_names, outcome.signals))}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        outcome = step_action(self.backend, self._actions, action, self.episode_seed)
        if isinstance(outcome, StepFailure):
            return self._observation, 0.0, outcome.terminated, outcome.truncated, outcome.info
        signals = outcome.signals
        ended_by = outcome.terminated_by or self._task_termination(signals, outcome.time)
        terms = self._evaluate(self._terms, signals, "reward", outcome.time)
        reward = float(self._weights @ np.asarray(terms)) + (self.task.on_termination if ended_by else 0.0)
        terminated = ended_by is not None
        truncated = not terminated and outcome.step_index >= self.max_steps
        self._observation = self._observe(signals)
        info = {
            "rho": outcome.rho,
            "sat": outcome.rho >= 0.0,
            "terminated_by": ended_by,
            "t": outcome.time,
            "signals": dict(zip(self.signal_names, signals)),
        }
        return self._observation, reward, terminated, truncated, info

    def close(self) -> None:
        self.backend.close()
        super().close()

    def _make_backend(self, zenoh: dict[str, Any]) -> SimulationBackend:
        """In process without a ``zenoh`` table, else over Zenoh to the cosim and monitor processes."""
        if not zenoh:
            from pomsrl.monitor import OnlineMonitor

            monitor = OnlineMonitor(self.formula, self.scenario.dt, derived=self.derived_signals)
            return InProcessBackend(self.scenario, monitor)
        from pomsrl.monitor.service import describe_monitor
        from pomsrl.tasks.remote import RemoteBackend, RemoteConfig

        expected = describe_monitor(self.task.spec, [as_derived(signal) for signal in self.derived_signals])
        return RemoteBackend(RemoteConfig.from_mapping(zenoh), self.scenario, expected)

    @property
    def signals(self) -> dict[str, float]:
        """The current named signals of the co-simulation."""
        return self.backend.signal_dict()

    @property
    def actions(self) -> list:
        """The scenario's actions in the order of the action vector (names, units, ranges)."""
        return list(self._actions)

    def _observe(self, signals: tuple[float, ...]) -> np.ndarray:
        values = np.asarray(signals)[self._observed] / self._scales
        return np.clip(values, -OBSERVATION_CLIP, OBSERVATION_CLIP).astype(np.float32)

    def _task_termination(self, signals: tuple[float, ...], time: float) -> str | None:
        if not self._end_names:
            return None
        margins = self._evaluate(self._ends, signals, "termination", time)
        return next((name for name, margin in zip(self._end_names, margins) if margin <= 0.0), None)

    def _evaluate(
        self,
        function: Callable[[Sequence[float]], tuple[float, ...]],
        signals: tuple[float, ...],
        what: str,
        time: float,
    ) -> tuple[float, ...]:
        try:
            return function(signals)
        except (ArithmeticError, ValueError) as error:  # a division by zero, sqrt of a negative number
            values = ", ".join(f"{name} = {value:g}" for name, value in zip(self.signal_names, signals))
            raise TaskError(
                f"task {self.task.name}: a {what} expression failed at t = {time:g} s ({error}) with {values}; "
                f"guard it (e.g. max(x, 1e-6)) in {self.task.path}"
            ) from None
