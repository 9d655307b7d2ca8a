"""One FMU instance opened through fmpy, with its hot-path FMI calls bound once.

fmpy does the loading (model description, extraction, binding every FMI function with its
ctypes signature). Its convenience methods (``setReal``, ``getReal``) build new ctypes arrays
on every call, which is most of the per-step cost; here the master pre-allocates the
value-reference and value arrays once and calls the bound C functions directly, checking the
status itself. FMI 2.0 and FMI 3.0 Co-Simulation differ only in a handful of calls, kept in
two small classes with the same interface.

A Model Exchange FMU (one without Co-Simulation, or one with both when the scenario names a
solver) is opened as such, and its "doStep" is the integration of
:class:`~pomsrl.cosim.model_exchange.ModelExchangeStepper` with the scenario's solver; the
rest of the hot path (set inputs, get outputs) is the same C calls.
"""

from __future__ import annotations

import ctypes
import difflib
import logging
import os
import platform
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pomsrl.cosim.errors import FMULoadError, FMUStepError, ScenarioError
from pomsrl.cosim.model_exchange import ModelExchangeStepper
from pomsrl.cosim.scenario import SOLVERS, SolverOptions, StartValue
from pomsrl.cosim.start_values import settable_names, start_value_problem
from pomsrl.fmi import PLATFORM_FOLDERS
from pomsrl.paths import REGULAR_FILE, file_kind, fmu_dir

logger = logging.getLogger(__name__)

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
STATUS_NAMES = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")

_REAL_TYPES = {"Real", "Float64"}
_VALUE_KINDS = {
    "Real": "real",
    "Float64": "real",
    "Integer": "integer",
    "Int32": "integer",
    "Enumeration": "integer",
    "Boolean": "boolean",
}


def _fmu_log(instance: str, status: int, category: bytes | None, message: bytes | None) -> None:
    """Route an FMU's log message to Python logging under ``cosim.fmu.<instance>``."""
    level = logging.WARNING if status in (WARNING, DISCARD) else logging.ERROR if status > DISCARD else logging.DEBUG
    text = message.decode("utf-8", "replace") if message else ""
    cat = category.decode("utf-8", "replace") if category else ""
    logging.getLogger(f"pomsrl.cosim.fmu.{instance}").log(level, "[%s] %s", cat, text)


@dataclass(frozen=True)
class HotCalls:
    """One step's FMI calls with their argument tuples built once.

    ``step_args[1]`` is the communication point, replaced by the master before each call.
    The functions are re-bound without ctypes ``argtypes`` (:func:`_unchecked`) and get
    ready-made ctypes arguments: the per-call conversion is what made fmpy's bound calls
    cost about twice as much.
    """

    set_function: Any
    set_args: tuple
    step_function: Any
    step_args: list
    get_function: Any
    get_args: tuple
    has_outputs: bool


def _unchecked(function: Any) -> Any:
    """The same C function as a ctypes prototype without argtypes (returns a C int status)."""
    address = ctypes.cast(function, ctypes.c_void_p).value
    if address is None:
        raise FMULoadError(f"the FMU's binary exports {function.__name__} as a null pointer")
    return ctypes.CFUNCTYPE(ctypes.c_int)(address)


class FMUInstance:
    """An instantiated FMU: variable lookup, start values, reset, and pre-bound step calls.

    :param name: instance name in the scenario (used in every message).
    :param path: the ``.fmu`` file.
    :param unzip_dir: where to extract it (once; resets never re-extract).
    :param solver: the scenario's solver for a Model Exchange FMU (None: Co-Simulation).
    """

    def __init__(self, name: str, path: Path, unzip_dir: Path, solver: SolverOptions | None = None) -> None:
        self.name = name
        self.path = path
        self.model_description = _read_description(name, path)
        md = self.model_description
        self.fmi_version = md.fmiMajorVersion
        if self.fmi_version not in (2, 3):
            raise FMULoadError(
                f"instance {name!r}: {path} is FMI {md.fmiVersion}; supported: FMI 2.0 and 3.0 "
                "(Co-Simulation, or Model Exchange with a solver)"
            )
        self.solver = solver
        interface = _interface(name, path, md, solver)
        self.variables = {v.name: v for v in md.modelVariables}
        self._unzip_dir = _extract(name, path, unzip_dir, interface.modelIdentifier, self.fmi_version)
        logger.info(
            "instance %s: loaded %s (FMI %s %s, made by %s), extracted to %s",
            name,
            path,
            md.fmiVersion,
            "Co-Simulation" if solver is None else f"Model Exchange, solver {solver.method}",
            md.generationTool or "an unnamed tool",
            self._unzip_dir,
        )
        self._api: _Fmi2Api | _Fmi3Api = (_Fmi2Api if self.fmi_version == 2 else _Fmi3Api)(self)
        self._api.instantiate()
        self._api.bind_life_cycle()
        self._setters = self._api.setters()
        self._start_plans: dict[tuple[str, ...], list[tuple[str, Any, Any, Any, list[int]]]] = {}
        self._start_kinds: dict[str, tuple[str, int]] = {}
        self.instantiated = True
        self.started = False  # start() has run: the next one resets first
        self.initialized = False  # initialisation mode has been left: fmi2/3Terminate is allowed
        self._input_vrs: Any = None
        self._input_values: Any = None
        self._n_inputs = 0
        self._output_vrs: Any = None
        self._n_outputs = 0
        self._output_target: Any = None

    # -- variables -------------------------------------------------------------------------

    def variable(self, name: str, *, where: str) -> Any:
        """The model variable called ``name``, or a ScenarioError that suggests close names."""
        variable = self.variables.get(name)
        if variable is None:
            close = difflib.get_close_matches(name, self.variables, n=3)
            hint = (
                f"did you mean {', '.join(close)}?"
                if close
                else (f"its variables are: {', '.join(sorted(self.variables)[:30])}")
            )
            raise ScenarioError(
                f"{where}: FMU {self.path.name} (instance {self.name!r}) has no variable {name!r}; {hint}"
            )
        return variable

    def start_variable(self, name: str, *, where: str) -> Any:
        """A variable the scenario gives a start value: FMI must let it be set before initialisation.

        Refused otherwise (see :mod:`pomsrl.cosim.start_values`), naming the variable's causality,
        variability and ``initial`` and the variables that can be set instead.
        """
        variable = self.variable(name, where=where)
        problem = start_value_problem(variable)
        if problem is not None:
            raise ScenarioError(
                f"{where}: cannot give {self.name}.{name} a start value: {problem}. "
                f"What FMU {self.path.name} lets you set: {settable_names(self.variables.values())}"
            )
        if variable.initial == "approx":
            logger.info(
                "%s: %s.%s has initial='approx': its start value is a guess the FMU may change during initialisation",
                where,
                self.name,
                name,
            )
        return variable

    def input_variable(self, name: str, *, where: str) -> Any:
        """A variable the master may set every step: it must be a Real input."""
        variable = self.variable(name, where=where)
        if variable.causality != "input":
            raise ScenarioError(
                f"{where}: {self.name}.{name} has causality {variable.causality!r}, not 'input'; "
                "only inputs can be connected to or driven by an action"
            )
        self._require_real(variable, where)
        return variable

    def readable_variable(self, name: str, *, where: str) -> Any:
        """A variable the master reads every step; non-outputs are allowed with a warning."""
        variable = self.variable(name, where=where)
        self._require_real(variable, where)
        if variable.causality not in ("output", "input", "parameter", "calculatedParameter"):
            logger.warning(
                "%s: %s.%s is not a declared output (causality %r); reading it anyway, but the FMU "
                "may not keep it up to date at communication points",
                where,
                self.name,
                name,
                variable.causality,
            )
        return variable

    def _require_real(self, variable: Any, where: str) -> None:
        if variable.type not in _REAL_TYPES:
            raise ScenarioError(
                f"{where}: {self.name}.{variable.name} is of type {variable.type}; connections, actions "
                "and signals carry real numbers (Real / Float64) only"
            )

    def direct_feedthrough(self, output: str) -> set[str]:
        """Inputs whose value reaches ``output`` within the same step (ModelStructure)."""
        inputs = {v.name for v in self.variables.values() if v.causality == "input"}
        for unknown in self.model_description.outputs:
            if unknown.variable.name == output:
                if unknown.dependencies is None:  # unspecified: the standard says "all knowns"
                    return inputs
                return {d.name for d in unknown.dependencies if d.name in inputs}
        return set()

    # -- wiring of the hot path -------------------------------------------------------------

    def bind_io(self, inputs: list[str], outputs: list[str], buffer: Any, offset: int) -> Any:
        """Pre-allocate the per-step arrays; outputs are written into ``buffer[offset:]``.

        Returns the ctypes array of input values that the master fills before each step.
        """
        vr_type = ctypes.c_uint32
        self._n_inputs = len(inputs)
        self._input_vrs = (vr_type * max(1, len(inputs)))(*(self.variables[n].valueReference for n in inputs))
        self._input_values = (ctypes.c_double * max(1, len(inputs)))()
        self._n_outputs = len(outputs)
        self._output_vrs = (vr_type * max(1, len(outputs)))(*(self.variables[n].valueReference for n in outputs))
        self._output_target = ctypes.cast(
            ctypes.byref(buffer, offset * ctypes.sizeof(ctypes.c_double)), ctypes.POINTER(ctypes.c_double)
        )
        return self._input_values

    def hot_calls(self, dt: float) -> HotCalls:
        """The three FMI calls of one step, bound to this instance's pre-allocated arrays."""
        return self._api.hot_calls(
            dt,
            self._input_vrs,
            self._n_inputs,
            self._input_values,
            self._output_vrs,
            self._n_outputs,
            self._output_target,
        )

    # -- life cycle -------------------------------------------------------------------------

    def start(self, start_values: Mapping[str, StartValue], start_time: float, stop_time: float) -> None:
        """(Re)start: reset if run before; apply start values; enter initialisation.

        Reset uses ``fmi2Reset``/``fmi3Reset``, which costs microseconds, instead of freeing and
        re-instantiating (milliseconds) or re-extracting the archive.
        """
        api = self._api
        if self.started:
            self._check("reset", api.reset(), start_time)
        self.started, self.initialized = True, False
        names = tuple(start_values)
        plan = self._start_plans.get(names)
        if plan is None:
            plan = self._start_plans[names] = self._start_plan(names)
        values = tuple(start_values.values())
        for kind, setter, vr_array, value_array, positions in plan:
            value_array[:] = [values[i] for i in positions]
            status = api.set_values(setter, vr_array, value_array, len(positions))
            if status > WARNING:
                given = ", ".join(f"{names[i]}={values[i]!r}" for i in positions)
                self._check(f"setting the {kind} start values {given}", status, start_time)
        self._check("enter initialization mode", api.enter_initialization(start_time, stop_time), start_time)

    def _start_plan(self, names: tuple[str, ...]) -> list[tuple[str, Any, Any, Any, list[int]]]:
        """One setter call per value kind for this set of names, with its arrays built once."""
        positions: dict[str, list[int]] = {}
        for index, name in enumerate(names):
            positions.setdefault(self._start_variable(name)[0], []).append(index)
        plan = []
        for kind, indices in positions.items():
            setter, element = self._setters[kind]
            vrs = (ctypes.c_uint32 * len(indices))(*(self._start_variable(names[i])[1] for i in indices))
            plan.append((kind, setter, vrs, (element * len(indices))(), indices))
        return plan

    def _start_variable(self, name: str) -> tuple[str, int]:
        """Kind (real/integer/boolean) and value reference of a variable given a start value."""
        cached = self._start_kinds.get(name)
        if cached is None:
            variable = self.start_variable(name, where=f"start values of instance {self.name!r}")
            kind = _VALUE_KINDS.get(variable.type)
            if kind is None:
                raise ScenarioError(
                    f"start value for {self.name}.{name}: variables of type {variable.type} cannot be set; "
                    "supported: Real/Float64, Integer/Int32/Enumeration, Boolean"
                )
            cached = self._start_kinds[name] = (kind, variable.valueReference)
        return cached

    def finish_initialization(self, start_time: float) -> None:
        """Leave initialisation mode once the master has set consistent inputs.

        A Model Exchange instance then runs its initial event iteration and enters
        continuous-time mode with a fresh solver.
        """
        self._check("exit initialization mode", self._api.exit_initialization(), start_time)
        self.initialized = True
        stepper = self._api.stepper
        if stepper is not None:
            try:
                stepper.start(start_time, self._api.dt)
            except Exception as error:
                raise FMUStepError(
                    f"instance {self.name!r} ({self.path.name}): starting Model Exchange with solver "
                    f"{stepper.options.method} failed at t={start_time:g} s: {error}",
                    instance=self.name,
                    time=start_time,
                ) from error

    def get_reals(self, names: list[str]) -> list[float]:
        """Read variables by name (slow path for diagnostics and tests)."""
        return self._api.get_reals([self.variables[n].valueReference for n in names])

    def close(self) -> None:
        """Terminate (if it has left initialisation mode: the FMI state machines allow fmi2/3Terminate
        only from there, and a signal can stop a start half-way) and free the instance; errors are
        only logged."""
        if self.instantiated:
            try:
                self._api.free(terminate=self.initialized)
            except Exception as error:  # noqa: BLE001 - a dying FMU must not hide the real error
                logger.warning("instance %s: freeing the FMU failed: %s", self.name, error)
            self.instantiated = False

    def _check(self, what: str, status: int, time: float) -> None:
        if status > WARNING:
            raise FMUStepError(
                f"instance {self.name!r} ({self.path.name}): {what} returned {STATUS_NAMES[status]} at t={time:g} s; "
                "see the FMU's log above (run with -v for FMU messages)",
                instance=self.name,
                time=time,
            )


def _interface(name: str, path: Path, md: Any, solver: SolverOptions | None) -> Any:
    """The interface to open: Co-Simulation, unless the scenario names a solver (Model Exchange)."""
    where = f"instance {name!r}: {path.name}"
    if solver is None:
        if md.coSimulation is not None:
            return md.coSimulation
        if md.modelExchange is not None:
            raise FMULoadError(
                f"{where} is a Model Exchange FMU without Co-Simulation, so the master integrates it itself: "
                f"name a solver in [instances.{name}], solver = {' or '.join(repr(s) for s in SOLVERS)} "
                "(docs/scenarios.md, 'Model Exchange FMUs')"
            )
        raise FMULoadError(f"{where} declares neither Co-Simulation nor Model Exchange")
    if md.modelExchange is None:
        raise FMULoadError(
            f"{where} has no Model Exchange interface, but [instances.{name}] names solver {solver.method!r}; "
            "remove solver (and its options) to run it as Co-Simulation"
        )
    return md.modelExchange


def _read_description(name: str, path: Path) -> Any:
    from fmpy import read_model_description

    kind = file_kind(path)
    if kind is None:
        hint = " (build pomsrl's own FMUs with `pomsrl fmus build`)" if fmu_dir().resolve() in path.parents else ""
        raise FMULoadError(f"instance {name!r}: FMU file {path} does not exist{hint}")
    if kind != REGULAR_FILE:
        raise FMULoadError(f"instance {name!r}: FMU file {path} is {kind}, not a regular file; give the .fmu file")
    try:
        return read_model_description(str(path))
    except zipfile.BadZipFile:
        raise FMULoadError(f"instance {name!r}: {path} is not a valid FMU (not a zip archive)") from None
    except KeyError as error:
        raise FMULoadError(f"instance {name!r}: {path} has no modelDescription.xml ({error})") from None
    except Exception as error:  # fmpy raises plain Exception for schema problems
        raise FMULoadError(f"instance {name!r}: cannot read the model description of {path}: {error}") from error


def _extract(name: str, path: Path, unzip_root: Path, identifier: str, version: int) -> Path:
    """Extract the archive once and check that it carries a binary for this platform."""
    target = unzip_root / name
    with zipfile.ZipFile(path) as archive:
        members = archive.namelist()
        binary = f"binaries/{PLATFORM_FOLDERS[version]}/{identifier}.so"
        if platform.system() != "Linux" or binary not in members:
            found = sorted({m.split("/")[1] for m in members if m.startswith("binaries/") and m.count("/") >= 2})
            raise FMULoadError(
                f"instance {name!r}: {path} has no binary {binary} for this platform "
                f"(platforms in the FMU: {', '.join(found) or 'none'}); rebuild or re-export it for "
                f"{PLATFORM_FOLDERS[version]}"
            )
        archive.extractall(target)
    return target


_LOG_MARKER = ctypes.c_int(0)
"""Its address is the componentEnvironment of pomsrl's FMI 2 callbacks: how the logger tells
pomsrl's instances from those of other code in the process."""
_FMI2_CALLBACKS: Any = None


def _fmi2_callbacks() -> Any:
    """The one FMI 2 callbacks structure of the process, made and registered once, never freed.

    Why once: FMI 2 loggers are variadic, so fmpy formats messages in a native proxy
    (``fmpy.logging.addLoggerProxy``) that forwards to *one process-wide* Python function, the
    last one registered. pomsrl used to register a new per-instance function for every
    instance and let it be freed with the instance; fmpy's own default callbacks (and every
    instance made since) then called freed memory, and the next FMU that logged crashed
    Python (issue 12). Now the one function registered stays alive for the whole process and
    routes by componentEnvironment: pomsrl's instances to Python logging
    (``pomsrl.cosim.fmu.<instance>``), any other FMU to fmpy's ``printLogMessage`` as before.
    """
    global _FMI2_CALLBACKS
    if _FMI2_CALLBACKS is None:
        from fmpy.fmi1 import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
            printLogMessage,
        )
        from fmpy.logging import addLoggerProxy

        marker = ctypes.addressof(_LOG_MARKER)

        def route(env: int | None, instance: bytes | None, status: int, category: bytes, message: bytes) -> None:
            if env == marker:
                _fmu_log((instance or b"?").decode("utf-8", "replace"), status, category, message)
            else:
                printLogMessage(env, instance, status, category, message)

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(route)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        callbacks.componentEnvironment = marker
        addLoggerProxy(ctypes.byref(callbacks))
        _FMI2_CALLBACKS = callbacks
    return _FMI2_CALLBACKS


def _me_hot_step(stepper: ModelExchangeStepper, dt: float) -> tuple[Any, list]:
    """A ``doStep`` stand-in with the master's argument layout: ``args[1]`` is the communication point."""

    def step(_component: Any, time: ctypes.c_double, h: float) -> int:
        return stepper.step(time.value, h)

    return step, [None, ctypes.c_double(0.0), dt]


def _open_interface(fmu: FMUInstance, model: type, slave: type) -> tuple[Any, ModelExchangeStepper | None]:
    """fmpy's object for the interface the scenario runs: the Model Exchange ``model`` with the
    stepper that integrates it when the instance names a solver, else the Co-Simulation ``slave``."""
    md = fmu.model_description
    exchange = fmu.solver is not None
    interface = md.modelExchange if exchange else md.coSimulation
    opened = (model if exchange else slave)(
        guid=md.guid,
        unzipDirectory=str(fmu._unzip_dir),
        modelIdentifier=interface.modelIdentifier,
        instanceName=fmu.name,
    )
    return opened, None if fmu.solver is None else ModelExchangeStepper(fmu.name, opened, md, fmu.solver)


class _Fmi2Api:
    """The FMI 2.0 calls the master needs, on fmpy's ``FMU2Slave`` (or ``FMU2Model`` for Model Exchange)."""

    def __init__(self, fmu: FMUInstance) -> None:
        from fmpy.fmi2 import FMU2Model, FMU2Slave

        self.fmu = fmu
        self.slave, self.stepper = _open_interface(fmu, FMU2Model, FMU2Slave)
        self.dll = self.slave.dll
        self.dt = 0.0

    def instantiate(self) -> None:
        name = self.fmu.name
        try:
            self.slave.instantiate(
                callbacks=_fmi2_callbacks(),
                loggingOn=logging.getLogger(f"pomsrl.cosim.fmu.{name}").isEnabledFor(logging.DEBUG),
            )
        except Exception as error:
            raise FMULoadError(f"instance {name!r}: fmi2Instantiate failed for {self.fmu.path}: {error}") from error
        self.component = self.slave.component

    def bind_life_cycle(self) -> None:
        """Unchecked prototypes of the reset/initialisation calls (run once per episode each)."""
        dll = self.dll
        self._c = ctypes.c_void_p(self.component)
        self._reset, self._setup = _unchecked(dll.fmi2Reset), _unchecked(dll.fmi2SetupExperiment)
        self._enter, self._exit = (
            _unchecked(dll.fmi2EnterInitializationMode),
            _unchecked(dll.fmi2ExitInitializationMode),
        )

    def reset(self) -> int:
        return self._reset(self._c)

    def setters(self) -> dict[str, tuple[Any, Any]]:
        """Per value kind: the unchecked setter and its ctypes element type."""
        dll = self.dll
        return {
            "real": (_unchecked(dll.fmi2SetReal), ctypes.c_double),
            "integer": (_unchecked(dll.fmi2SetInteger), ctypes.c_int),
            "boolean": (_unchecked(dll.fmi2SetBoolean), ctypes.c_int),
        }

    def set_values(self, setter: Any, vrs: Any, values: Any, n: int) -> int:
        return setter(self._c, vrs, ctypes.c_size_t(n), values)

    def enter_initialization(self, start_time: float, stop_time: float) -> int:
        false, true = ctypes.c_int(0), ctypes.c_int(1)
        status = self._setup(
            self._c, false, ctypes.c_double(0.0), ctypes.c_double(start_time), true, ctypes.c_double(stop_time)
        )
        if status > WARNING:
            return status
        return self._enter(self._c)

    def exit_initialization(self) -> int:
        return self._exit(self._c)

    def hot_calls(self, dt, in_vrs, n_in, in_values, out_vrs, n_out, out_target) -> HotCalls:  # noqa: ANN001
        c, dll = ctypes.c_void_p(self.component), self.dll
        self.dt = dt
        step, step_args = (
            (_unchecked(dll.fmi2DoStep), [c, ctypes.c_double(0.0), ctypes.c_double(dt), ctypes.c_int(1)])
            if self.stepper is None
            else _me_hot_step(self.stepper, dt)
        )
        return HotCalls(
            _unchecked(dll.fmi2SetReal),
            (c, in_vrs, ctypes.c_size_t(n_in), in_values),
            step,
            step_args,
            _unchecked(dll.fmi2GetReal),
            (c, out_vrs, ctypes.c_size_t(n_out), out_target),
            n_out > 0,
        )

    def get_reals(self, vrs: list[int]) -> list[float]:
        return self.slave.getReal(vrs)

    def free(self, terminate: bool) -> None:
        if terminate:
            self.dll.fmi2Terminate(self.component)
        self.slave.freeInstance()


class _Fmi3Api:
    """The FMI 3.0 calls the master needs, on fmpy's ``FMU3Slave`` (or ``FMU3Model`` for Model Exchange)."""

    def __init__(self, fmu: FMUInstance) -> None:
        from fmpy.fmi3 import FMU3Model, FMU3Slave

        self.fmu = fmu
        self.slave, self.stepper = _open_interface(fmu, FMU3Model, FMU3Slave)
        self.dll = self.slave.dll
        self.dt = 0.0
        self._flags = [ctypes.c_bool() for _ in range(3)]
        self._last_time = ctypes.c_double()

    def instantiate(self) -> None:
        name = self.fmu.name
        try:
            self.slave.instantiate(
                loggingOn=logging.getLogger(f"pomsrl.cosim.fmu.{name}").isEnabledFor(logging.DEBUG),
                logMessage=lambda env, status, category, message: _fmu_log(name, status, category, message),
            )
        except Exception as error:
            function = "fmi3InstantiateCoSimulation" if self.stepper is None else "fmi3InstantiateModelExchange"
            raise FMULoadError(f"instance {name!r}: {function} failed for {self.fmu.path}: {error}") from error
        self.component = self.slave.component

    def bind_life_cycle(self) -> None:
        """Unchecked prototypes of the reset/initialisation calls (run once per episode each)."""
        dll = self.dll
        self._c = ctypes.c_void_p(self.component)
        self._reset = _unchecked(dll.fmi3Reset)
        self._enter, self._exit = (
            _unchecked(dll.fmi3EnterInitializationMode),
            _unchecked(dll.fmi3ExitInitializationMode),
        )

    def reset(self) -> int:
        return self._reset(self._c)

    def setters(self) -> dict[str, tuple[Any, Any]]:
        """Per value kind: the unchecked setter and its ctypes element type."""
        dll = self.dll
        return {
            "real": (_unchecked(dll.fmi3SetFloat64), ctypes.c_double),
            "integer": (_unchecked(dll.fmi3SetInt32), ctypes.c_int32),
            "boolean": (_unchecked(dll.fmi3SetBoolean), ctypes.c_bool),
        }

    def set_values(self, setter: Any, vrs: Any, values: Any, n: int) -> int:
        return setter(self._c, vrs, ctypes.c_size_t(n), values, ctypes.c_size_t(n))

    def enter_initialization(self, start_time: float, stop_time: float) -> int:
        false, true = ctypes.c_bool(False), ctypes.c_bool(True)
        return self._enter(
            self._c, false, ctypes.c_double(0.0), ctypes.c_double(start_time), true, ctypes.c_double(stop_time)
        )

    def exit_initialization(self) -> int:
        return self._exit(self._c)

    def hot_calls(self, dt, in_vrs, n_in, in_values, out_vrs, n_out, out_target) -> HotCalls:  # noqa: ANN001
        c, dll = ctypes.c_void_p(self.component), self.dll
        flags = [ctypes.byref(f) for f in self._flags]
        self.dt = dt
        step, step_args = (
            (
                _unchecked(dll.fmi3DoStep),
                [
                    c,
                    ctypes.c_double(0.0),
                    ctypes.c_double(dt),
                    ctypes.c_bool(True),
                    *flags,
                    ctypes.byref(self._last_time),
                ],
            )
            if self.stepper is None
            else _me_hot_step(self.stepper, dt)
        )
        return HotCalls(
            _unchecked(dll.fmi3SetFloat64),
            (c, in_vrs, ctypes.c_size_t(n_in), in_values, ctypes.c_size_t(n_in)),
            step,
            step_args,
            _unchecked(dll.fmi3GetFloat64),
            (c, out_vrs, ctypes.c_size_t(n_out), out_target, ctypes.c_size_t(n_out)),
            n_out > 0,
        )

    def get_reals(self, vrs: list[int]) -> list[float]:
        return self.slave.getFloat64(vrs)

    def free(self, terminate: bool) -> None:
        if terminate:
            self.dll.fmi3Terminate(self.component)
        self.slave.freeInstance()


def default_unzip_root() -> Path:
    """A per-process temporary folder for extracted FMUs."""
    import tempfile

    return Path(tempfile.mkdtemp(prefix=f"pomsrl-fmus-{os.getpid()}-"))
