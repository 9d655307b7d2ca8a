"""A Model Exchange FMU stepped like a Co-Simulation one: the master integrates it.

An FMU that offers Model Exchange (only, or besides Co-Simulation when the scenario asks) has
no ``doStep``: it gives its continuous states and their derivatives, and the importer's solver
moves them forward. :class:`ModelExchangeStepper` is that importer for one instance. It uses
fmpy's own solvers, as ``fmpy.simulate_fmu`` does (``fmpy.simulation.simulateME``): CVode from
SUNDIALS (:class:`fmpy.sundials.CVodeSolver`, variable step, relative tolerance, absolute
tolerance = tolerance x the state's nominal) or :class:`fmpy.simulation.ForwardEuler` with a
fixed step. One communication step ``[t, t + dt]`` is integrated with the inputs the master
set before it held constant; time events (``nextEventTime``), state events (event indicators
crossing zero) and step events (``completedIntegratorStep``) stop the integration there, run
the event iteration and go on, again as ``simulateME`` does.
"""

from __future__ import annotations

import logging
import math
from typing import Any

from pomsrl.cosim.scenario import SolverOptions

logger = logging.getLogger(__name__)

OK, ERROR = 0, 3


class _NoInput:
    """fmpy's solvers call ``input.apply(t)`` in CVode's root function; the master sets inputs itself."""

    def apply(self, time: float, *args: Any, **kwargs: Any) -> None:
        return None


class ModelExchangeStepper:
    """Integrates one Model Exchange instance over communication steps.

    :param name: instance name (for messages).
    :param model: fmpy's ``FMU2Model`` or ``FMU3Model``, instantiated.
    :param model_description: fmpy's model description of the FMU.
    :param options: the scenario's solver options of the instance.
    """

    def __init__(self, name: str, model: Any, model_description: Any, options: SolverOptions) -> None:
        self.name = name
        self.model = model
        self.md = model_description
        self.options = options
        self._fmi3 = model_description.fmiMajorVersion == 3
        self._needs_completed_step = bool(
            getattr(model_description.modelExchange, "needsCompletedIntegratorStep", True)
            if self._fmi3
            else not model_description.modelExchange.completedIntegratorStepNotNeeded
        )
        self._solver: Any = None
        self._next_event: float | None = None

    # -- episode -----------------------------------------------------------------------------

    def start(self, start_time: float, dt: float) -> None:
        """After exitInitializationMode: the initial event iteration, continuous-time mode, a fresh solver."""
        self._event_iteration()
        self.model.enterContinuousTimeMode()
        model, md = self.model, self.md
        arguments = {
            "nx": md.numberOfContinuousStates,
            "nz": md.numberOfEventIndicators,
            "get_x": model.getContinuousStates,
            "set_x": model.setContinuousStates,
            "get_dx": model.getContinuousStateDerivatives if self._fmi3 else model.getDerivatives,
            "get_z": model.getEventIndicators,
            "input": _NoInput(),
        }
        if self.options.method == "euler":
            from fmpy.simulation import ForwardEuler

            self._solver = ForwardEuler(**arguments)
        else:
            from fmpy.sundials import CVodeSolver

            self._solver = CVodeSolver(
                get_nominals=model.getNominalsOfContinuousStates,
                set_time=model.setTime,
                startTime=start_time,
                maxStep=self.options.max_step or dt,
                relativeTolerance=self.options.tolerance,
                **arguments,
            )

    def step(self, t: float, h: float) -> int:
        """Integrate from ``t`` to ``t + h``; an FMI-like status (the reason is logged)."""
        try:
            self._integrate(t, t + h)
        except Exception as error:  # noqa: BLE001 - fmpy raises plain exceptions for FMI and CVode errors
            logger.error(
                "instance %s: integrating [%g, %g] s with %s failed: %s",
                self.name,
                t,
                t + h,
                self.options.method,
                error,
            )
            return ERROR
        return OK

    # -- inside a step -------------------------------------------------------------------------

    def _integrate(self, t: float, end: float) -> None:
        model, solver = self.model, self._solver
        fixed = self.options.method == "euler"
        n = max(1, round((end - t) / self.options.step)) if fixed and self.options.step else 1
        time = t
        for i in range(1, n + 1):
            target = end if i == n else t + i * (end - t) / n
            while not _reached(time, target):
                goal = target
                if self._next_event is not None and self._next_event < goal and not _reached(self._next_event, goal):
                    goal = self._next_event
                state_event, _roots, time = solver.step(time, goal)
                model.setTime(time)
                step_event = False
                if self._needs_completed_step:
                    step_event, terminate = model.completedIntegratorStep()
                    if terminate:
                        raise RuntimeError(f"the FMU asked to terminate the simulation at t={time:g} s")
                time_event = self._next_event is not None and _reached(time, self._next_event)
                if state_event or step_event or time_event:
                    model.enterEventMode()
                    if self._event_iteration():
                        solver.reset(time)
                    model.enterContinuousTimeMode()

    def _event_iteration(self) -> bool:
        """Update discrete states until they settle; whether the continuous states changed."""
        update = self.model.updateDiscreteStates if self._fmi3 else self.model.newDiscreteStates
        values_changed = False
        for _ in range(1000):
            needed, terminate, _nominals, changed, next_defined, next_time = update()
            values_changed |= bool(changed)
            if terminate:
                raise RuntimeError("the FMU asked to terminate the simulation during an event")
            if not needed:
                self._next_event = float(next_time) if next_defined else None
                return values_changed
        raise RuntimeError("the event iteration did not converge in 1000 rounds")


def _reached(time: float, target: float) -> bool:
    return time >= target or math.isclose(time, target, rel_tol=1e-12, abs_tol=1e-14)
