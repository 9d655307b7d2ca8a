"""The fixed-step co-simulation master.

One communication step from ``t_k`` to ``t_k + dt`` (``t_k = start + k*dt``, never summed):

1. the action values are written into the value buffer;
2. every instance in dependency order (see :func:`gauss_seidel_order`) gets its inputs from the
   buffer, then ``doStep(t_k, dt)``, then its outputs are read straight into the buffer. In
   **Gauss–Seidel** order (the default) the inputs are computed just before the instance steps,
   so outputs of instances already stepped in this step are at ``t_k + dt``, the others still
   at ``t_k``; in **Jacobi** order (``[simulation] order = "jacobi"``) every instance's inputs
   are computed first, all from the values at ``t_k``, as libcosim does;
3. the named signals and the termination expressions are evaluated from the buffer.

Initialisation (:meth:`CoSimulation.reset`) follows FMI: start values before initialisation
mode, then inputs propagated from outputs in dependency order (repeated while a value changes,
for FMUs whose outputs depend on their inputs at initialisation), then each instance leaves
initialisation mode in dependency order with the final outputs of those before it, so an FMU
that computes its outputs only on leaving it (as pythonfmu's do) still feeds fresh values to
the instances after it.

Everything that can be resolved once is: value references, ctypes arrays, the compiled
expressions (one generated function per instance for its inputs, one for all signals). The
hot loop allocates nothing but the small tuples those functions return.
"""

from __future__ import annotations

import ctypes
import logging
import math
import shutil
import weakref
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

from pomsrl.cosim import watch
from pomsrl.cosim.errors import FMUStepError, ScenarioError
from pomsrl.cosim.expressions import VariableRef, compile_tuple
from pomsrl.cosim.fmu import STATUS_NAMES, WARNING, FMUInstance, HotCalls, default_unzip_root
from pomsrl.cosim.scenario import (
    ACTION_INSTANCE,
    Scenario,
    StartValue,
    referenced_variables,
)
from pomsrl.cosim.start_values import value_problem

logger = logging.getLogger(__name__)

ACTION_PREFIX = ACTION_INSTANCE
"""Actions occupy the first slots of the value buffer under the pseudo-instance ``action``."""


@dataclass(frozen=True)
class _StepPlan:
    """Everything one instance needs in the hot loop, bound once."""

    name: str
    index: int  # position of the instance in the scenario's declaration order
    feed: Any  # f(buffer) -> tuple of input values, or None without inputs
    inputs: Any  # ctypes array filled from feed
    n_inputs: int
    calls: HotCalls


class StepFailed(FMUStepError):
    """A ``doStep`` (or the set/get around it) returned Discard, Error or Fatal."""


class NonFiniteSignal(FMUStepError):
    """A signal became NaN or infinite; the message names the signal and the variables it reads."""


class CoSimulation:
    """Runs a :class:`~cosim.scenario.Scenario`: reset per episode, step per control action.

    :param scenario: the validated system description.
    :param unzip_dir: where the FMUs are extracted once (a temporary folder by default,
        removed by :meth:`close`).
    """

    def __init__(self, scenario: Scenario, *, unzip_dir: Path | None = None) -> None:
        self.scenario = scenario
        self.dt = scenario.dt
        self._owns_unzip_dir = unzip_dir is None
        self._unzip_dir = unzip_dir or default_unzip_root()
        if self._owns_unzip_dir:  # removed even if close() is never called
            weakref.finalize(self, shutil.rmtree, self._unzip_dir, True)
        self.instances: dict[str, FMUInstance] = {}
        try:
            for name, spec in scenario.instances.items():
                self.instances[name] = FMUInstance(name, spec.fmu, self._unzip_dir, spec.solver)
            self._resolve()
        except BaseException:
            self.close()
            raise
        self.action_names = tuple(scenario.actions)
        self.signal_names = tuple(scenario.signals)
        logger.info(
            "scenario %s (%s): %d instances, dt %g s, stop time %g s, %s order; actions %s; signals %s",
            scenario.name,
            scenario.path or "built in memory",
            len(self.instances),
            self.dt,
            scenario.stop_time,
            scenario.order,
            ", ".join(self.action_names) or "none",
            ", ".join(self.signal_names),
        )
        self.time = 0.0
        self.step_index = 0
        self.signals: tuple[float, ...] = ()
        self.terminated_by: str | None = None
        self.progress: ctypes.Array[ctypes.c_int64] | None = None
        """Optional shared int array (:mod:`pomsrl.cosim.watch`): element 0 is set to the slot of the
        instance (``slot_base`` + its declaration index) before its FMI calls and to -1 after
        them, element 2 to the step reached and element 3 counts steps, so a supervisor can name
        the FMU that killed the process or stopped returning."""
        self.slot_base = 0
        watched = watch.attach(self)  # set when a supervisor watches this process (pomsrl simulate/train)
        if watched is not None:
            self.progress, self.slot_base = watched

    # -- set-up --------------------------------------------------------------------------

    def _resolve(self) -> None:
        """Check every name against the FMUs, lay out the buffer and compile the expressions."""
        scenario = self.scenario
        read = referenced_variables(scenario)
        slots: dict[VariableRef, int] = {}
        for index, action_name in enumerate(scenario.actions):
            slots[VariableRef(ACTION_PREFIX, action_name)] = index
        offsets = {}
        for name, variables in read.items():
            offsets[name] = len(slots)
            for variable in variables:
                self.instances[name].readable_variable(variable, where=f"scenario {scenario.name}")
                slots[VariableRef(name, variable)] = len(slots)
        self._values = (ctypes.c_double * max(1, len(slots)))()
        self._slots = slots
        self._check_start_values()

        feeds: dict[str, list[tuple[str, str]]] = {name: [] for name in self.instances}
        for connection in scenario.connections:
            where = f"scenario {scenario.name}, connection {connection.source.text} -> {connection.target}"
            self.instances[connection.target.instance].input_variable(connection.target.variable, where=where)
            feeds[connection.target.instance].append(
                (connection.target.variable, connection.adapter.wrap(connection.source.source(slots)))
            )
        for action in scenario.actions.values():
            plain = f"v[{slots[VariableRef(ACTION_PREFIX, action.name)]}]"
            for target in action.targets:
                where = f"scenario {scenario.name}, action {action.name!r} -> {target.target}"
                self.instances[target.target.instance].input_variable(target.target.variable, where=where)
                source = plain if target.expression is None else target.expression.source(slots)
                feeds[target.target.instance].append((target.target.variable, target.adapter.wrap(source)))

        self.order = gauss_seidel_order(scenario, self.instances)
        self._jacobi = scenario.order == "jacobi"
        self._plans = []
        for name in self.order:
            instance = self.instances[name]
            inputs = [variable for variable, _ in feeds[name]]
            input_values = instance.bind_io(inputs, read[name], self._values, offsets[name])
            feed = compile_tuple([source for _, source in feeds[name]], f"inputs of {name}") if inputs else None
            self._plans.append(
                _StepPlan(
                    name,
                    list(scenario.instances).index(name),
                    feed,
                    input_values,
                    len(inputs),
                    instance.hot_calls(self.dt),
                )
            )
        self._signal_function = compile_tuple(
            [e.source(slots) for e in scenario.signals.values()] or ["0.0"], "signals"
        )
        self._termination = tuple(scenario.termination)
        self._termination_function = compile_tuple(
            [e.source(slots) for e in scenario.termination.values()] or ["1.0"], "termination"
        )

    def _check_start_values(self) -> None:
        """Refuse start values (scenario, randomised) that the FMUs would ignore, before any run."""
        where = str(self.scenario.path or self.scenario.name)
        for name, spec in self.scenario.instances.items():
            for variable in spec.parameters:
                self.instances[name].start_variable(variable, where=f"{where} [instances.{name}] parameters")
        for item in self.scenario.randomize:
            self.instances[item.target.instance].start_variable(item.target.variable, where=f"{where} [randomize]")

    # -- episode ---------------------------------------------------------------------------

    def start_values(
        self, seed: int | None, overrides: Mapping[str, StartValue] | None = None
    ) -> dict[str, dict[str, StartValue]]:
        """Start values of every instance for an episode: scenario, then randomised, then overrides.

        The randomised values are drawn in the order of the ``[randomize]`` table from the
        SplitMix64 sequence of the seed (:func:`splitmix64`), so an episode is reproducible
        from its seed alone, on any platform and Python version.
        """
        values = {name: dict(spec.parameters) for name, spec in self.scenario.instances.items()}
        if seed is not None:
            state = seed
            for item in self.scenario.randomize:
                state, unit = splitmix64(state)
                drawn: StartValue = (
                    int(unit * (2**31 - 1)) if item.is_seed else item.low + unit * (item.high - item.low)
                )
                values[item.target.instance][item.target.variable] = drawn
        for key, value in (overrides or {}).items():
            instance, _, variable = key.partition(".") if isinstance(key, str) else ("", "", "")
            if instance not in values or not variable:
                raise ScenarioError(
                    f"start value override {key!r}: write it as instance.variable "
                    f"with an instance of {', '.join(values)}"
                )
            where = f"start value override {key}"
            problem = value_problem(self.instances[instance].start_variable(variable, where=where), value)
            if problem is not None:
                raise ScenarioError(f"{where} = {value!r} refused: {problem}")
            values[instance][variable] = value
        return values

    def reset(self, seed: int | None = None, overrides: Mapping[str, StartValue] | None = None) -> tuple[float, ...]:
        """Start a new episode at t = 0 and return the initial signals.

        Instances are reset in place (fmi2Reset/fmi3Reset), never re-extracted or
        re-instantiated, and get their start values before initialisation mode. In it, inputs
        are set from outputs in dependency order, pass after pass until no value changes (at
        most one pass per instance: FMUs whose outputs depend on their inputs, and cycles,
        need more than one). Then each instance in turn gets its inputs from the final outputs
        of those before it, leaves initialisation mode and has its outputs read, so the values
        an FMU computes only on leaving initialisation reach the instances after it, and the
        first signals describe the initialised system.
        """
        start_values = self.start_values(seed, overrides)
        logger.debug("episode of %s: seed %s, %d overrides", self.scenario.name, seed, len(overrides or {}))
        stop_time = self.scenario.stop_time
        self.time = 0.0  # errors during initialisation report t = 0, not the last episode's end
        self.step_index = 0
        progress = self.progress
        base = self.slot_base
        for index, (name, instance) in enumerate(self.instances.items()):
            if progress is not None:
                progress[0] = base + index
            instance.start(start_values[name], 0.0, stop_time)
        values = self._values
        for index in range(len(self.action_names)):
            values[index] = 0.0
        previous = None
        for _ in range(len(self._plans)):
            for plan in self._plans:
                self._exchange_at_initialization(plan, "initialisation")
            snapshot = bytes(values)
            if snapshot == previous:
                break
            previous = snapshot
        for plan in self._plans:
            if progress is not None:
                progress[0] = base + plan.index
            calls = plan.calls
            if plan.feed is not None:
                plan.inputs[0 : plan.n_inputs] = plan.feed(values)
                self._check(plan.name, "set inputs before leaving initialisation", calls.set_function(*calls.set_args))
            self.instances[plan.name].finish_initialization(0.0)
            if calls.has_outputs:
                self._check(plan.name, "get outputs after initialisation", calls.get_function(*calls.get_args))
        if progress is not None:
            progress[0], progress[2] = -1, 0
            progress[3] += 1
        self.terminated_by = None
        self.signals = self._evaluate_signals()
        return self.signals

    def _exchange_at_initialization(self, plan: _StepPlan, when: str) -> None:
        """Set one instance's inputs from the buffer and read its outputs back (initialisation mode)."""
        calls = plan.calls
        if self.progress is not None:
            self.progress[0] = self.slot_base + plan.index
        if plan.feed is not None:
            plan.inputs[0 : plan.n_inputs] = plan.feed(self._values)
            self._check(plan.name, f"set inputs at {when}", calls.set_function(*calls.set_args))
        if calls.has_outputs:
            self._check(plan.name, f"get outputs at {when}", calls.get_function(*calls.get_args))

    def step(self, action: Sequence[float]) -> tuple[float, ...]:
        """Advance one communication step with ``action`` (physical units, scenario order).

        Returns the signals at the new time. Sets :attr:`terminated_by` to the name of the first
        termination expression that is <= 0, if any. Raises :class:`StepFailed` when an FMU
        refuses the step and :class:`NonFiniteSignal` on NaN/inf, naming instance and time.
        """
        if len(action) != len(self.action_names):
            raise ScenarioError(
                f"step: expected {len(self.action_names)} action values ({', '.join(self.action_names)}), "
                f"got {len(action)}"
            )
        values = self._values
        # ctypes arrays take any sequence in a slice assignment; typeshed's stub accepts only a list
        values[0 : len(action)] = action  # type: ignore[call-overload]
        t = self.step_index * self.dt
        communication_point = ctypes.c_double(t)
        progress = self.progress
        base = self.slot_base
        # Jacobi: every instance's inputs from the values at t_k, before any instance steps
        fed = [None if plan.feed is None else plan.feed(values) for plan in self._plans] if self._jacobi else None
        for position, plan in enumerate(self._plans):
            calls = plan.calls
            if progress is not None:
                progress[0] = base + plan.index
            if plan.feed is not None:
                plan.inputs[0 : plan.n_inputs] = plan.feed(values) if fed is None else fed[position]
                if calls.set_function(*calls.set_args) > WARNING:
                    self._fail(plan.name, "fmiSetReal of the inputs", t)
            step_args = calls.step_args
            step_args[1] = communication_point
            if calls.step_function(*step_args) > WARNING:
                self._fail(plan.name, f"doStep(t={t:g}, h={self.dt:g})", t)
            if calls.has_outputs and calls.get_function(*calls.get_args) > WARNING:
                self._fail(plan.name, "fmiGetReal of the outputs", t)
        self.step_index += 1
        if progress is not None:  # outside any FMU call: a supervisor's watchdog ignores the time from here
            progress[0], progress[2] = -1, self.step_index
            progress[3] += 1
        self.time = self.step_index * self.dt
        self.signals = self._evaluate_signals()
        try:
            ends = self._termination_function(values)
        except (ArithmeticError, ValueError) as error:
            self._expression_failed(self.scenario.termination, "termination condition", error)
        for name, value in zip(self._termination, ends):
            if value <= 0.0:
                self.terminated_by = name
                break
        return self.signals

    def _evaluate_signals(self) -> tuple[float, ...]:
        try:
            signals = self._signal_function(self._values)
        except (ArithmeticError, ValueError) as error:  # 1/0, overflow, a math domain error
            self._expression_failed(self.scenario.signals, "signal", error)
        # one check per step (inf - inf is nan), then per value: not just a sum that overflowed
        if not math.isfinite(sum(signals)) and not all(math.isfinite(value) for value in signals):
            self._non_finite(signals)
        return signals

    @property
    def at_stop_time(self) -> bool:
        """Whether the episode has reached the scenario's stop time (truncation, not termination)."""
        return self.step_index >= self.scenario.steps

    def signal_dict(self) -> dict[str, float]:
        """The current signals by name (convenience; the tuple is the fast path)."""
        return dict(zip(self.signal_names, self.signals))

    def read(self, reference: str) -> float:
        """Current value of ``instance.variable`` (slow path: diagnostics and tests)."""
        instance, _, variable = reference.partition(".")
        if instance not in self.instances:
            raise ScenarioError(f"read {reference!r}: no instance {instance!r}")
        self.instances[instance].variable(variable, where=f"read {reference!r}")
        return self.instances[instance].get_reals([variable])[0]

    # -- failures --------------------------------------------------------------------------

    def _check(self, instance: str, what: str, status: int) -> None:
        if status > WARNING:
            self._fail(instance, what, self.time, status)

    def _fail(self, instance: str, what: str, time: float, status: int | None = None) -> None:
        if self.progress is not None:  # the call returned: a watchdog must not count the time from here
            self.progress[0] = -1
        hint = ""
        if self.step_index == 0 and "doStep" in what:
            hint = (
                f"; the FMU may refuse the communication step dt={self.dt:g} s: check its "
                "documentation and set [simulation] dt to a step it accepts"
            )
        label = f" ({STATUS_NAMES[status]})" if status is not None else ""
        raise StepFailed(
            f"instance {instance!r} ({self.instances[instance].path.name}): {what} failed{label} "
            f"at t={time:g} s{hint}; the episode ends here (run with -v to see the FMU's log)",
            instance=instance,
            time=time,
        )

    def _expression_failed(self, expressions: Mapping[str, Any], kind: str, error: Exception) -> NoReturn:
        """Name the scenario expression that raised (each one evaluated alone, on the error path only)."""
        for name, expression in expressions.items():
            try:
                compile_tuple([expression.source(self._slots)], kind)(self._values)
            except (ArithmeticError, ValueError) as failure:
                values = ", ".join(f"{ref}={self._values[self._slots[ref]]!r}" for ref in expression.references)
                raise NonFiniteSignal(
                    f"{kind} {name!r} = {expression.text} cannot be evaluated at t={self.time:g} s: "
                    f"{type(failure).__name__}: {failure} (with {values or 'no variables'}); "
                    "fix the expression in the scenario (e.g. guard a division)",
                    instance=expression.references[0].instance if expression.references else "?",
                    time=self.time,
                ) from None
        raise NonFiniteSignal(
            f"a {kind} cannot be evaluated at t={self.time:g} s: {error}", instance="?", time=self.time
        )

    def _non_finite(self, signals: Sequence[float]) -> None:
        bad = [name for name, value in zip(self.signal_names, signals) if not math.isfinite(value)]
        name = bad[0]
        expression = self.scenario.signals[name]
        culprits = [
            f"{ref}={self._values[self._slots[ref]]!r}"
            for ref in expression.references
            if not math.isfinite(self._values[self._slots[ref]])
        ]
        instance = (
            culprits[0].split(".")[0]
            if culprits
            else expression.references[0].instance
            if expression.references
            else "?"
        )
        raise NonFiniteSignal(
            f"signal {name!r} = {expression.text} is {signals[self.signal_names.index(name)]!r} at "
            f"t={self.time:g} s (non-finite inputs: "
            f"{', '.join(culprits) or 'none: the expression itself overflowed'}); the episode ends here",
            instance=instance,
            time=self.time,
        )

    # -- clean-up --------------------------------------------------------------------------

    def close(self) -> None:
        """Free every FMU and remove the extraction folder if we created it."""
        for instance in self.instances.values():
            instance.close()
        if self._owns_unzip_dir:
            shutil.rmtree(self._unzip_dir, ignore_errors=True)

    def __enter__(self) -> CoSimulation:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def splitmix64(state: int) -> tuple[int, float]:
    """One step of SplitMix64 (Steele, Lea & Flood 2014): the next state and a float in [0, 1).

    Seeding a ``random.Random`` costs about 9 us, more than the rest of an episode reset;
    this costs well under one per draw and needs no generator object.
    """
    state = (state + 0x9E3779B97F4A7C15) & 0xFFFFFFFFFFFFFFFF
    z = state
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & 0xFFFFFFFFFFFFFFFF
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & 0xFFFFFFFFFFFFFFFF
    z ^= z >> 31
    return state, (z >> 11) * 2.0**-53


def gauss_seidel_order(scenario: Scenario, instances: Mapping[str, FMUInstance]) -> list[str]:
    """Order instances so that each runs after the instances its inputs come from.

    Instance-level cycles are legal in co-simulation (each member then sees the other's value
    from the previous step); members of a cycle keep their order of declaration. A cycle made
    only of direct-feedthrough paths is an algebraic loop, which a fixed-step master cannot
    solve, and is refused naming the variables on it.
    """
    if scenario.order == "gauss-seidel":  # in Jacobi order every value crosses a step boundary
        _check_algebraic_loops(scenario, instances)
    names = list(scenario.instances)
    upstream: dict[str, set[str]] = {name: set() for name in names}
    for target, references in _dataflow(scenario):
        for reference in references:
            if reference.instance not in (target.instance, ACTION_INSTANCE):
                upstream[target.instance].add(reference.instance)
    order: list[str] = []
    remaining = list(names)
    while remaining:
        ready = [n for n in remaining if not (upstream[n] & set(remaining))]
        # In a cycle nothing is ready: break it at the first declared member.
        chosen = ready[0] if ready else remaining[0]
        order.append(chosen)
        remaining.remove(chosen)
    return order


def _dataflow(scenario: Scenario) -> list[tuple[VariableRef, tuple[VariableRef, ...]]]:
    """Every input the master sets, with the variables its value is computed from."""
    flows = [(c.target, c.source.references) for c in scenario.connections]
    for action in scenario.actions.values():
        for target in action.targets:
            if target.expression is not None:
                flows.append((target.target, target.expression.references))
    return flows


def _check_algebraic_loops(scenario: Scenario, instances: Mapping[str, FMUInstance]) -> None:
    """Depth-first search for a cycle in the graph output -> input -> (feedthrough) output."""
    edges: dict[str, set[str]] = {}
    for target_ref, references in _dataflow(scenario):
        target = str(target_ref)
        for reference in references:
            if reference.instance != ACTION_INSTANCE:
                edges.setdefault(str(reference), set()).add(target)
        instance = instances[target_ref.instance]
        for output in instance.model_description.outputs:
            name = output.variable.name
            if target_ref.variable in instance.direct_feedthrough(name):
                edges.setdefault(target, set()).add(f"{target_ref.instance}.{name}")
    visiting: list[str] = []
    done: set[str] = set()

    def visit(node: str) -> None:
        if node in done:
            return
        if node in visiting:
            cycle = visiting[visiting.index(node) :] + [node]
            raise ScenarioError(
                f"scenario {scenario.name}: algebraic loop {' -> '.join(cycle)}: every link passes "
                "a value within the same step (direct feedthrough), which a fixed-step master cannot "
                "solve; break it with an FMU whose output does not depend directly on its input"
            )
        visiting.append(node)
        for successor in edges.get(node, ()):
            visit(successor)
        visiting.pop()
        done.add(node)

    for node in list(edges):
        visit(node)
