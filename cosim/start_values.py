"""Which FMU variables take a start value, by the FMI rules, and what to say when one does not.

Why: an FMU ignores a value set on a variable it computes itself. An OpenModelica vehicle whose
speed ``v`` is a local fixed by its own initial equations (``v = 0``) accepts
``fmi2SetReal(v, 20)`` and starts at rest all the same, so a scenario that "sets" it silently
describes another experiment than the one that runs. FMI 2.0 (section 2.2.7, the table of
``fmi2SetXXX`` per state) and FMI 3.0 (section 2.4.7.4) allow setting a variable before
initialisation only if its variability is not ``constant`` and its ``initial`` is ``exact`` or
``approx`` (parameters and inputs always are; a local or output only if the model description
says so). Anything else is refused here, naming the variable's attributes and what can be set
instead.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

SETTABLE_INITIAL = ("exact", "approx")
"""Values of ``initial`` whose start value the FMU takes (``approx``: as a guess it may change)."""

_MAX_LISTED = 20


def effective_initial(variable: Any) -> str | None:
    """The variable's ``initial``: as declared, else the FMI default for its causality/variability.

    fmpy fills in the default already; this repeats the rule for variables built by hand and
    for FMI 1 descriptions, where fmpy leaves it empty.
    """
    if variable.initial:
        return str(variable.initial)
    if variable.causality == "independent":
        return None
    if variable.causality in ("parameter", "structuralParameter", "input") or variable.variability == "constant":
        return "exact"
    return "calculated"


def start_value_problem(variable: Any) -> str | None:
    """Why ``variable`` cannot take a start value (a phrase), or None if it can."""
    initial = effective_initial(variable)
    described = f"causality {variable.causality!r}, variability {variable.variability!r}, initial {initial or 'none'!r}"
    if variable.causality == "independent":
        return f"it is the independent variable (time) ({described}); the master sets the time"
    if variable.variability == "constant":
        return f"it is a constant ({described}): its value is fixed in the model description"
    if initial not in SETTABLE_INITIAL:
        computed = "its initial equations" if variable.causality == "local" else "its initialisation"
        return (
            f"it is {_article(variable.causality)} {variable.causality} the FMU computes during {computed} "
            f"({described}), so a start value would be ignored"
        )
    return None


def settable_names(variables: Iterable[Any]) -> str:
    """The variables that do take a start value, parameters first, for a message's "instead"."""
    variables = list(variables)
    parameters = [v.name for v in variables if v.causality == "parameter" and start_value_problem(v) is None]
    others = [
        v.name
        for v in variables
        if v.causality != "parameter" and v.causality != "input" and start_value_problem(v) is None
    ]
    inputs = [v.name for v in variables if v.causality == "input"]
    parts = []
    for label, names in (("parameters", parameters), ("other variables with initial exact/approx", others)):
        if names:
            shown = ", ".join(names[:_MAX_LISTED]) + (
                f" (+{len(names) - _MAX_LISTED} more)" if len(names) > _MAX_LISTED else ""
            )
            parts.append(f"{label}: {shown}")
    if inputs:
        parts.append(f"inputs (better driven by a connection or an action): {', '.join(inputs[:_MAX_LISTED])}")
    return "; ".join(parts) if parts else "none: the FMU takes no start values"


def _article(word: str) -> str:
    return "an" if word[:1] in "aeiou" else "a"


_NUMBER_TYPES = {"Real": "a number", "Float64": "a number", "Integer": "an integer", "Int32": "an integer"}


def value_problem(variable: Any, value: object) -> str | None:
    """Why ``value`` cannot be the start value of ``variable`` (a phrase), or None if it can.

    Why: a start value arrives from the network too (a RESET's overrides), and an FMU given a
    string, an infinity or ``v0 = 1e300`` computes nonsense without an error. So the value must
    have the variable's type, be finite, and lie within the ``min``/``max`` it declares.
    """
    kind = variable.type
    if kind == "Boolean":
        return None if isinstance(value, bool) else f"a Boolean takes true or false, got {value!r}"
    if kind in ("Enumeration", "Integer", "Int32"):
        if isinstance(value, bool) or not isinstance(value, int):
            return f"an {kind} takes an integer, got {value!r}"
        if not -(2**31) <= value < 2**31:
            return f"{value!r} does not fit a 32-bit integer"
    elif kind in _NUMBER_TYPES:
        if isinstance(value, bool) or not isinstance(value, int | float):
            return f"a {kind} takes a number, got {value!r}"
        try:
            finite = math.isfinite(value)
        except OverflowError:  # an integer beyond the doubles
            finite = False
        if not finite:
            return f"the value {value!r} is not finite" if isinstance(value, float) else "the value is beyond 1e308"
    else:
        return None  # other types are refused where their setter is looked up
    for bound, text in (("min", variable.min), ("max", variable.max)):
        if text in (None, ""):
            continue
        limit = float(text)
        if (bound == "min" and value < limit) or (bound == "max" and value > limit):
            return f"{value!r} lies outside [{variable.min}, {variable.max}], the range the FMU declares (min/max)"
    return None
