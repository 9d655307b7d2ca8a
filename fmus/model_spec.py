"""The variable declaration of one of our FMU models (``fmus/<Model>/model.toml``).

Why: each variable is declared once, in TOML, and everything that must agree about it (the C
struct and value-reference table, the FMI 2 and FMI 3 model descriptions) is generated from
this one parsed form, so nothing is written twice. Mistakes in the file are reported with the
file, the variable and the allowed values, as :class:`~pomsrl.fmus.errors.FMUBuildError`.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import TypeGuard

from pomsrl.fmus.errors import FMUBuildError

# Units the models may use, with their SI base-unit exponents (FMI 2.0 spec, section 2.2.2).
UNITS: dict[str, dict[str, int]] = {
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "s": {"s": 1},
    "rad": {"rad": 1},
}

CAUSALITIES = ("parameter", "input", "output")
TYPES = ("Real", "Integer")
# Allowed variabilities per causality; the first is the default.
VARIABILITIES = {
    "parameter": ("fixed", "tunable"),
    "input": ("continuous", "discrete"),
    "output": ("continuous", "discrete"),
}
C_TYPES = ("double", "int32_t", "uint64_t")
VARIABLE_KEYS = {"name", "causality", "variability", "type", "unit", "start", "description"}
INTERNAL_KEYS = {"name", "ctype", "description"}
MODEL_KEYS = {"description", "fmi3", "stop_time", "step_size", "variables", "internal"}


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

    @property
    def c_type(self) -> str:
        return "double" if self.type == "Real" else "int32_t"


@dataclass(frozen=True)
class InternalField:
    """Model state that is not an FMI variable (e.g. a PRNG state); saved with the FMU state."""

    name: str
    ctype: str
    description: str = ""


@dataclass(frozen=True)
class ModelSpec:
    """A parsed ``model.toml``: the model identifier is its folder name."""

    name: str
    folder: Path
    description: str
    variables: tuple[Variable, ...]
    internal: tuple[InternalField, ...]
    fmi3: bool
    stop_time: float
    step_size: float

    @property
    def outputs(self) -> tuple[Variable, ...]:
        return tuple(v for v in self.variables if v.causality == "output")

    @property
    def units(self) -> list[str]:
        return sorted({v.unit for v in self.variables if v.unit})


def _c_identifier(text: object) -> TypeGuard[str]:
    return isinstance(text, str) and text.isidentifier() and text.isascii()


def _parse_variable(entry: object, where: str, vr: int) -> Variable:
    if not isinstance(entry, dict):
        raise FMUBuildError(f"{where}: each variable must be an inline table, got {entry!r}")
    unknown = set(entry) - VARIABLE_KEYS
    if unknown:
        raise FMUBuildError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: {sorted(VARIABLE_KEYS)}")
    name = entry.get("name")
    if not _c_identifier(name):
        raise FMUBuildError(f"{where}: variable name {name!r} must be a C identifier (letters, digits, _)")
    where = f"{where} ({name})"
    causality = entry.get("causality")
    if causality not in CAUSALITIES:
        raise FMUBuildError(f"{where}: causality {causality!r} is not one of {CAUSALITIES}")
    type_ = entry.get("type")
    if type_ not in TYPES:
        raise FMUBuildError(f"{where}: type {type_!r} is not one of {TYPES}")
    allowed: tuple[str, ...] = VARIABILITIES[causality]
    if type_ == "Integer" and causality != "parameter":
        allowed = ("discrete",)
    variability = entry.get("variability", allowed[0])
    if variability not in allowed:
        raise FMUBuildError(
            f"{where}: variability {variability!r} is not allowed for a {type_} {causality}; use one of {allowed}"
        )
    unit = entry.get("unit")
    if unit is not None and unit not in UNITS:
        raise FMUBuildError(
            f"{where}: unit {unit!r} is not defined; known units: {sorted(UNITS)} "
            "(add it to pomsrl/fmus/model_spec.py UNITS with its SI exponents)"
        )
    if type_ == "Integer" and unit is not None:
        raise FMUBuildError(f"{where}: Integer variables take no unit")
    start = entry.get("start")
    if causality == "output":
        if start is not None:
            raise FMUBuildError(f"{where}: outputs are calculated and take no start value; remove 'start'")
    elif start is None:
        raise FMUBuildError(f"{where}: a {causality} needs a start value")
    elif type_ == "Integer" and (isinstance(start, bool) or not isinstance(start, int)):
        raise FMUBuildError(f"{where}: start {start!r} of an Integer must be an integer")
    elif type_ == "Real" and (
        isinstance(start, bool) or not isinstance(start, int | float) or not math.isfinite(start)
    ):
        raise FMUBuildError(f"{where}: start {start!r} of a Real must be a finite number")
    if type_ == "Real" and start is not None:
        start = float(start)
    return Variable(
        name=name,
        causality=causality,
        variability=variability,
        type=type_,
        value_reference=vr,
        unit=unit,
        start=start,
        description=str(entry.get("description", "")),
    )


def _parse_internal(entry: object, where: str) -> InternalField:
    if not isinstance(entry, dict) or not _c_identifier(entry.get("name")):
        raise FMUBuildError(f"{where}: each internal field needs a C identifier 'name', got {entry!r}")
    unknown = set(entry) - INTERNAL_KEYS
    if unknown:
        raise FMUBuildError(
            f"{where} ({entry['name']}): unknown key(s) {sorted(unknown)}; allowed: {sorted(INTERNAL_KEYS)}"
        )
    ctype = entry.get("ctype")
    if ctype not in C_TYPES:
        raise FMUBuildError(f"{where} ({entry['name']}): ctype {ctype!r} is not one of {C_TYPES}")
    return InternalField(name=entry["name"], ctype=ctype, description=str(entry.get("description", "")))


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
    unknown = set(model) - MODEL_KEYS
    if unknown:
        raise FMUBuildError(f"{path}: unknown key(s) {sorted(unknown)} in [model]; allowed: {sorted(MODEL_KEYS)}")
    variables = tuple(
        _parse_variable(entry, f"{path}: variables[{i}]", i + 1) for i, entry in enumerate(model.get("variables", []))
    )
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
    )
