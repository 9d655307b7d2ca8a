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

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

from pomsrl.cosim.errors import FMUStepError, ScenarioError
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.scenario import Action, Scenario, StartValue
from pomsrl.monitor import OnlineMonitor
from pomsrl.transport.errors import MonitorUnavailable

logger = logging.getLogger(__name__)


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


@dataclass(frozen=True, slots=True)
class StepFailure:
    """A step that produced no signals: an FMU failed (the episode terminates) or the monitor was
    lost while the backend waits for one (the episode is truncated); ``info`` says which."""

    info: dict[str, object]
    terminated: bool
    truncated: bool


def step_action(
    backend: SimulationBackend, actions: Sequence[Action], action: object, episode: int | None
) -> Outcome | StepFailure:
    """One environment step: the normalised ``action`` in [-1, 1]^n onto the scenario's action
    ranges, then ``backend.step``; what an environment does with an FMU failure or a lost monitor.

    ValueError for an action of the wrong length or with a non-finite entry (values beyond
    [-1, 1] are clipped, as a Box action space's users expect).
    """
    import numpy as np

    values = np.asarray(action, dtype=np.float64).reshape(-1)
    if values.shape != (len(actions),) or not np.all(np.isfinite(values)):
        raise ValueError(f"action must be {len(actions)} finite numbers in [-1, 1], got {action!r}")
    physical = [a.scale(min(1.0, max(-1.0, float(x)))) for a, x in zip(actions, values)]
    try:
        return backend.step(physical)
    except FMUStepError as failure:
        logger.error("episode %s ended by an FMU failure: %s", episode, failure)
        return StepFailure(_failed(fmu_error=str(failure), t=failure.time), terminated=True, truncated=False)
    except MonitorUnavailable as lost:
        if not backend.waits_for_monitor:
            raise
        logger.error("episode %s ended: %s", episode, lost)
        return StepFailure(_failed(monitor_error=str(lost), t=math.nan), terminated=False, truncated=True)


def _failed(**why: object) -> dict[str, object]:
    return {"rho": math.nan, "sat": False, "reward": 0.0, **why}
