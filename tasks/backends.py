"""Where an environment's steps run: in this process, or over Zenoh in three processes.

An environment (:class:`~pomsrl.tasks.env.TaskEnv`, :class:`~pomsrl.carfollowing.env.CarFollowingEnv`)
talks to a backend only through :class:`SimulationBackend`: ``reset`` and ``step`` return the
co-simulation's signals and the monitor's robustness for that step. :class:`InProcessBackend`
wires the :class:`~pomsrl.cosim.master.CoSimulation` and the :class:`~pomsrl.monitor.online.OnlineMonitor`
directly; :class:`pomsrl.tasks.remote.RemoteBackend` sends the same requests to ``pomsrl
cosim serve`` and gets the robustness from ``pomsrl monitor serve``. Both run the same classes on
the same float64 values, so an episode is identical step by step (tests/zenoh/test_equivalence.py).
Nothing here knows a case study: any scenario and any spec.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

from pomsrl.cosim.errors import ScenarioError
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.scenario import Scenario, StartValue
from pomsrl.monitor import OnlineMonitor


@dataclass(frozen=True, slots=True)
class Outcome:
    """What one reset or step produced."""

    signals: tuple[float, ...]
    rho: float
    time: float
    step_index: int
    terminated_by: str | None


class SimulationBackend(Protocol):
    """The co-simulation plus monitor, as the environment sees them.

    ``step`` raises :class:`~cosim.errors.FMUStepError` (with ``.instance`` and ``.time``) when
    an FMU fails, wherever it runs.
    """

    signal_names: tuple[str, ...]
    action_names: tuple[str, ...]

    @property
    def waits_for_monitor(self) -> bool:
        """True: a lost monitor ends the episode (truncated) instead of raising MonitorUnavailable."""
        ...

    def reset(self, seed: int, overrides: Mapping[str, StartValue] | None) -> Outcome: ...

    def step(self, action: Sequence[float]) -> Outcome: ...

    def signal_dict(self) -> dict[str, float]: ...

    def close(self) -> None: ...


class InProcessBackend:
    """The co-simulation and the monitor in this process (tests, sweeps)."""

    waits_for_monitor = False

    def __init__(self, scenario: Scenario, monitor: OnlineMonitor) -> None:
        missing = [name for name in monitor.signals if name not in scenario.signals]
        if missing:
            raise ScenarioError(
                f"scenario {scenario.name}: the spec reads {', '.join(missing)}, which [signals] does not define "
                f"(it defines {', '.join(scenario.signals)})"
            )
        self.sim = CoSimulation(scenario)
        self.monitor = monitor
        self.signal_names = self.sim.signal_names
        self.action_names = self.sim.action_names
        self._monitor_signals = tuple(monitor.signals)
        self._monitor_index = [self.signal_names.index(name) for name in self._monitor_signals]

    def reset(self, seed: int, overrides: Mapping[str, StartValue] | None) -> Outcome:
        signals = self.sim.reset(seed, overrides)
        self.monitor.reset()
        return Outcome(signals, self._robustness(signals), self.sim.time, 0, None)

    def step(self, action: Sequence[float]) -> Outcome:
        signals = self.sim.step(action)
        return Outcome(signals, self._robustness(signals), self.sim.time, self.sim.step_index, self.sim.terminated_by)

    def _robustness(self, signals: tuple[float, ...]) -> float:
        return self.monitor.update({name: signals[i] for name, i in zip(self._monitor_signals, self._monitor_index)})

    def signal_dict(self) -> dict[str, float]:
        return self.sim.signal_dict()

    def close(self) -> None:
        self.sim.close()
