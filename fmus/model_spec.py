"""The variable declaration of one of our FMU models (``fmus/<Model>/model.toml``).

Why: each variable is declared once, in TOML, and everything that must agree about it (the C
struct and value-reference table, the FMI 2 and FMI 3 model descriptions) is generated from
this one parsed form, so nothing is written twice. Mistakes in the file are reported with the
file, the variable and the allowed values, as :class:`~pomsrl.fmus.errors.FMUBuildError`.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeGuard

from pomsrl.errors import check_known_keys
from pomsrl.fmi import C_KEYWORDS
from pomsrl.fmus.errors import FMUBuildError

# Units the models may use, with their SI base-unit exponents (FMI 2.0 spec, section 2.2.2).
UNITS: dict[str, dict[str, int]] = {
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "s": {"s": 1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "kg": {"kg": 1},
    "N": {"kg": 1, "m": 1, "s": -2},
}

SI_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
"""Exponent keys of a unit definition (FMI 2.0 section 2.2.2, FMI 3.0 section 2.4.3)."""
UNIT_KEYS = {*SI_BASE_UNITS, "factor", "offset"}

CAUSALITIES = ("parameter", "input", "output")
TYPES = ("Real", "Integer", "Boolean")
# Allowed variabilities per causality; the first is the default.
VARIABILITIES = {
    "parameter": ("fixed", "tunable"),
    "input": ("continuous", "discrete"),
    "output": ("continuous", "discrete"),
}
C_TYPES = ("double", "int32_t", "int64_t", "uint64_t")
VARIABLE_KEYS = {"name", "causality", "variability", "type", "unit", "start", "min", "max", "description"}
INTERNAL_KEYS = {"name", "ctype", "length", "description"}
STATE_KEYS = {"name", "derivative_unit"}
CO_SIMULATION, MODEL_EXCHANGE = "co-simulation", "model-exchange"
INTERFACES = (CO_SIMULATION, MODEL_EXCHANGE)
"""FMI interfaces a model can be built with; Model Exchange needs ``states``."""
DERIVATIVE_PREFIX = "der_"
"""The generated derivative of state ``x`` is the local variable ``der_x``."""
MODEL_KEYS = {
    "description",
    "fmi3",
    "stop_time",
    "step_size",
    "variable_step",
    "nonfinite_inputs",
    "units",
    "annotation",
    "variables",
    "internal",
    "interfaces",
    "states",
}


@dataclass(frozen=True)
class Variable:
    """One FMI variable; its value reference is its 1-based position (0 is time)."""

    name: str
    causality: str
    variability: str
    type: str
    value_reference: int
    unit: str | None = None
    start: float | int | None = None
    description: str = ""
    min: float | int | None = None
    """Declared lower bound (FMI ``min``): an importer refuses start values below it."""
    max: float | int | None = None
    """Declared upper bound (FMI ``max``)."""
    derivative_of: int | None = None
    """For a generated state derivative (causality ``local``): the value reference of its state."""

    @property
    def c_type(self) -> str:
        return "double" if self.type == "Real" else "int32_t"  # Booleans are stored as 0 / 1


@dataclass(frozen=True)
class InternalField:
    """Model state that is not an FMI variable (e.g. a PRNG state); saved with the FMU state."""

    name: str
    ctype: str
    description: str = ""
    length: int | None = None
    """None: a scalar; n: a C array of n elements (e.g. a monitor's window state)."""


@dataclass(frozen=True)
class ModelSpec:
    """A parsed ``model.toml``: the model identifier is its folder name.

    :param variable_step: the FMU accepts any communication step size
        (``canHandleVariableCommunicationStepSize``); false when ``model.c`` refuses all but
        a fixed one.
    :param nonfinite_inputs: Real inputs may be set to inf or NaN; ``model.c`` then decides
        what they mean (by default the framework refuses non-finite values at set time).
    :param unit_definitions: every unit a variable uses -> its SI exponents (with ``factor``
        and ``offset``); an empty mapping declares the unit without a BaseUnit.
    :param annotation: ``(tag, attributes)`` written as the tool annotation ``pomsrl`` of the
        model description, or None.
    :param interfaces: the FMI interfaces built (:data:`INTERFACES`); one binary serves all.
    :param states: value references of the continuous states (Real outputs), in state-vector
        order; each has a generated local ``der_<name>`` in ``variables`` (after the declared ones).
    """

    name: str
    folder: Path
    description: str
    variables: tuple[Variable, ...]
    internal: tuple[InternalField, ...]
    fmi3: bool
    stop_time: float
    step_size: float
    variable_step: bool = True
    nonfinite_inputs: bool = False
    unit_definitions: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    annotation: tuple[str, tuple[tuple[str, str], ...]] | None = None
    interfaces: tuple[str, ...] = (CO_SIMULATION,)
    states: tuple[int, ...] = ()

    @property
    def outputs(self) -> tuple[Variable, ...]:
        return tuple(v for v in self.variables if v.causality == "output")

    @property
    def derivatives(self) -> tuple[Variable, ...]:
        """The generated state derivatives, in state order."""
        return tuple(v for v in self.variables if v.derivative_of is not None)

    @property
    def model_exchange(self) -> bool:
        return MODEL_EXCHANGE in self.interfaces

    @property
    def co_simulation(self) -> bool:
        return CO_SIMULATION in self.interfaces

    @property
    def units(self) -> list[str]:
        return sorted({v.unit for v in self.variables if v.unit})


def _c_identifier(text: object) -> TypeGuard[str]:
    return isinstance(text, str) and text.isidentifier() and text.isascii() and text not in C_KEYWORDS


def _parse_units(table: object, path: Path) -> dict[str, dict[str, float]]:
    """The model's own ``units`` table merged over :data:`UNITS`."""
    units: dict[str, dict[str, float]] = {name: dict(exponents) for name, exponents in UNITS.items()}
    if table is None:
        return units
    if not isinstance(table, dict):
        raise FMUBuildError(f"{path}: units must be a table of unit name -> {{ m = 1, s = -1, ... }}")
    for name, definition in table.items():
        if not isinstance(definition, dict):
            raise FMUBuildError(f"{path}: unit {name!r} must be a table of SI exponents, got {definition!r}")
        check_known_keys(definition, sorted(UNIT_KEYS), f"in unit {name!r} of {path}", FMUBuildError)
        for key, value in definition.items():
            integer = key in SI_BASE_UNITS
            if isinstance(value, bool) or not isinstance(value, int if integer else int | float):
                kind = "an integer exponent" if integer else "a number"
                raise FMUBuildError(f"{path}: unit {name!r}: {key} = {value!r} must be {kind}")
        units[name] = dict(definition)
    return units


def _parse_annotation(table: object, path: Path) -> tuple[str, tuple[tuple[str, str], ...]] | None:
    if table is None:
        return None
    if not isinstance(table, dict) or not _c_identifier(table.get("tag")):
        raise FMUBuildError(f"{path}: annotation must be a table with a 'tag' (an XML element name) and string values")
    attributes = tuple((k, v) for k, v in table.items() if k != "tag")
    bad = [k for k, v in attributes if not isinstance(v, str) or not _c_identifier(k)]
    if bad:
        raise FMUBuildError(f"{path}: annotation attribute(s) {bad} must be identifiers with string values")
    return table["tag"], attributes


def _parse_variable(entry: object, where: str, vr: int, units: Mapping[str, object] = UNITS) -> Variable:
    if not isinstance(entry, dict):
        raise FMUBuildError(f"{where}: each variable must be an inline table, got {entry!r}")
    check_known_keys(entry, sorted(VARIABLE_KEYS), f"in {where}", FMUBuildError)
    name = entry.get("name")
    if not _c_identifier(name):
        raise FMUBuildError(
            f"{where}: variable name {name!r} must be a C identifier (letters, digits, _; not a C keyword)"
        )
    where = f"{where} ({name})"
    causality = entry.get("causality")
    if causality not in CAUSALITIES:
        raise FMUBuildError(f"{where}: causality {causality!r} is not one of {CAUSALITIES}")
    type_ = entry.get("type")
    if type_ not in TYPES:
        raise FMUBuildError(f"{where}: type {type_!r} is not one of {TYPES}")
    allowed: tuple[str, ...] = VARIABILITIES[causality]
    if type_ in ("Integer", "Boolean") and causality != "parameter":
        allowed = ("discrete",)
    variability = entry.get("variability", allowed[0])
    if variability not in allowed:
        raise FMUBuildError(
            f"{where}: variability {variability!r} is not allowed for a {type_} {causality}; use one of {allowed}"
        )
    unit = entry.get("unit")
    if unit is not None and unit not in units:
        raise FMUBuildError(
            f"{where}: unit {unit!r} is not defined; known units: {sorted(units)} "
            "(define it in the model's units table, or in pomsrl/fmus/model_spec.py UNITS, with its SI exponents)"
        )
    if type_ != "Real" and unit is not None:
        raise FMUBuildError(f"{where}: {type_} variables take no unit")
    start = entry.get("start")
    if causality == "output":
        if start is not None:
            raise FMUBuildError(f"{where}: outputs are calculated and take no start value; remove 'start'")
    elif start is None:
        raise FMUBuildError(f"{where}: a {causality} needs a start value")
    elif type_ == "Integer" and (isinstance(start, bool) or not isinstance(start, int)):
        raise FMUBuildError(f"{where}: start {start!r} of an Integer must be an integer")
    elif type_ == "Boolean" and not isinstance(start, bool):
        raise FMUBuildError(f"{where}: start {start!r} of a Boolean must be true or false")
    elif type_ == "Real" and (
        isinstance(start, bool) or not isinstance(start, int | float) or not math.isfinite(start)
    ):
        raise FMUBuildError(f"{where}: start {start!r} of a Real must be a finite number")
    if type_ == "Real" and start is not None:
        start = float(start)
    bounds = _bounds(entry, type_, start, where)
    return Variable(
        name=name,
        causality=causality,
        variability=variability,
        type=type_,
        value_reference=vr,
        unit=unit,
        start=start,
        description=str(entry.get("description", "")),
        min=bounds[0],
        max=bounds[1],
    )


def _bounds(entry: dict, type_: str, start: float | int | None, where: str) -> tuple[float | None, float | None]:
    """The optional ``min``/``max`` of a Real or Integer, checked against each other and the start."""
    bounds = []
    for key in ("min", "max"):
        value = entry.get(key)
        numeric = isinstance(value, int | float) and not isinstance(value, bool)
        if value is not None and (type_ == "Boolean" or not numeric or not math.isfinite(value)):
            raise FMUBuildError(f"{where}: {key} {value!r} must be a finite number (and only Real/Integer take one)")
        bounds.append(None if value is None else value)
    low, high = bounds
    if low is not None and high is not None and low > high:
        raise FMUBuildError(f"{where}: min {low!r} is above max {high!r}")
    if start is None or isinstance(start, bool):
        return low, high
    if (low is not None and start < low) or (high is not None and start > high):
        raise FMUBuildError(f"{where}: start {start!r} lies outside [min, max] = [{low}, {high}]")
    return low, high


def _parse_internal(entry: object, where: str) -> InternalField:
    if not isinstance(entry, dict) or not _c_identifier(entry.get("name")):
        raise FMUBuildError(f"{where}: each internal field needs a C identifier 'name', got {entry!r}")
    check_known_keys(entry, sorted(INTERNAL_KEYS), f"in {where} ({entry['name']})", FMUBuildError)
    ctype = entry.get("ctype")
    if ctype not in C_TYPES:
        raise FMUBuildError(f"{where} ({entry['name']}): ctype {ctype!r} is not one of {C_TYPES}")
    length = entry.get("length")
    if length is not None and (isinstance(length, bool) or not isinstance(length, int) or length < 1):
        raise FMUBuildError(f"{where} ({entry['name']}): length {length!r} must be an integer >= 1")
    return InternalField(name=entry["name"], ctype=ctype, description=str(entry.get("description", "")), length=length)


def _parse_interfaces(value: object, path: Path) -> tuple[str, ...]:
    if value is None:
        return (CO_SIMULATION,)
    if not (isinstance(value, list) and value and all(item in INTERFACES for item in value)):
        raise FMUBuildError(f"{path}: interfaces must be a non-empty list of {list(INTERFACES)}, got {value!r}")
    return tuple(item for item in INTERFACES if item in value)


def _parse_states(
    entries: object, variables: tuple[Variable, ...], units: Mapping[str, object], path: Path
) -> tuple[Variable, ...]:
    """The derivative variables ``der_<state>`` of the declared states (Real continuous outputs)."""
    if entries is None:
        return ()
    if not isinstance(entries, list):
        raise FMUBuildError(f"{path}: states must be a list of {{ name = ..., derivative_unit = ... }} tables")
    by_name = {v.name: v for v in variables}
    derivatives = []
    for index, entry in enumerate(entries):
        where = f"{path}: states[{index}]"
        if not isinstance(entry, dict) or set(entry) - STATE_KEYS:
            raise FMUBuildError(f"{where}: each state is a table with keys {sorted(STATE_KEYS)}, got {entry!r}")
        state = by_name.get(entry.get("name"))  # type: ignore[arg-type]
        if state is None or state.causality != "output" or state.type != "Real" or state.variability != "continuous":
            raise FMUBuildError(
                f"{where}: state {entry.get('name')!r} must name a continuous Real output of this model "
                f"(outputs: {[v.name for v in variables if v.causality == 'output']})"
            )
        unit = entry.get("derivative_unit")
        if unit is not None and unit not in units:
            raise FMUBuildError(
                f"{where} ({state.name}): derivative_unit {unit!r} is not defined; known: {sorted(units)}"
            )
        derivatives.append(
            Variable(
                name=DERIVATIVE_PREFIX + state.name,
                causality="local",
                variability="continuous",
                type="Real",
                value_reference=len(variables) + index + 1,
                unit=unit,
                description=f"Time derivative of {state.name}",
                derivative_of=state.value_reference,
            )
        )
    states = [d.derivative_of for d in derivatives]
    if len(set(states)) != len(states):
        raise FMUBuildError(f"{path}: a state is listed twice in states")
    return tuple(derivatives)


def load_model_spec(path: Path) -> ModelSpec:
    """Parse and check ``fmus/<Model>/model.toml``; the folder name is the model identifier."""
    folder = path.parent
    if not _c_identifier(folder.name):
        raise FMUBuildError(f"{folder}: a model folder name must be a C identifier (it is the modelIdentifier)")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as error:
        raise FMUBuildError(f"{path}: not valid TOML: {error}") from error
    model = data.get("model")
    if not isinstance(model, dict):
        raise FMUBuildError(f"{path}: missing the [model] table")
    check_known_keys(model, sorted(MODEL_KEYS), f"in [model] of {path}", FMUBuildError)
    units = _parse_units(model.get("units"), path)
    variables = tuple(
        _parse_variable(entry, f"{path}: variables[{i}]", i + 1, units)
        for i, entry in enumerate(model.get("variables", []))
    )
    derivatives = _parse_states(model.get("states"), variables, units, path)
    variables += derivatives
    interfaces = _parse_interfaces(model.get("interfaces"), path)
    if MODEL_EXCHANGE in interfaces and not derivatives:
        raise FMUBuildError(f"{path}: interfaces lists {MODEL_EXCHANGE!r}, which needs continuous states: add 'states'")
    internal = tuple(
        _parse_internal(entry, f"{path}: internal[{i}]") for i, entry in enumerate(model.get("internal", []))
    )
    names = [v.name for v in variables] + [f.name for f in internal] + ["time"]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise FMUBuildError(f"{path}: names declared twice (or reserved 'time'): {duplicates}")
    if not any(v.causality == "output" for v in variables):
        raise FMUBuildError(f"{path}: the model declares no outputs")
    return ModelSpec(
        name=folder.name,
        folder=folder,
        description=str(model.get("description", "")),
        variables=variables,
        internal=internal,
        fmi3=bool(model.get("fmi3", False)),
        stop_time=float(model.get("stop_time", 10.0)),
        step_size=float(model.get("step_size", 0.1)),
        variable_step=bool(model.get("variable_step", True)),
        nonfinite_inputs=bool(model.get("nonfinite_inputs", False)),
        unit_definitions={v.unit: units[v.unit] for v in variables if v.unit},
        annotation=_parse_annotation(model.get("annotation"), path),
        interfaces=interfaces,
        states=tuple(d.derivative_of for d in derivatives if d.derivative_of is not None),
    )
