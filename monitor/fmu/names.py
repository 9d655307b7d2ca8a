"""Which names the monitor FMU can give its variables and itself, and why others are refused.

Signals become FMI variables and fields of the C struct the FMU framework keeps them in, so a
name must be valid three ways: an FMI name that every importer accepts (the standard's
structured naming convention, ``bname = nondigit { digit | nondigit }`` with ``nondigit`` a
letter or ``_``: no dots, brackets, spaces or quotes, which would mean structure or need
quoting), a C identifier that is not a keyword, and unique among the FMU's variables
(``time`` is the independent variable; ``rho``, ``sat`` and ``rho_<k>`` are the outputs).
The pSTL lexer already restricts signal names to ``[A-Za-z_][A-Za-z0-9_]*``; units, the
model name and derived signals from code arrive by other roads, so every name is checked here.
"""

from __future__ import annotations

import re

from pomsrl.fmi import C_KEYWORDS
from pomsrl.monitor.errors import ExportError

_BNAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
RESERVED = frozenset({"time"})
"""Names the framework gives its own variables."""


def name_problem(name: object) -> str | None:
    """The rule ``name`` breaks as a variable name of the monitor FMU, or None if it is valid."""
    if not isinstance(name, str) or not name:
        return "an FMI variable name is a non-empty string"
    if _BNAME.fullmatch(name) is None:
        bad = next((c for c in name if not (c.isascii() and (c.isalnum() or c == "_"))), None)
        if bad is None:  # starts with a digit
            return "FMI structured naming: a name starts with a letter or '_' (bname = nondigit { digit | nondigit })"
        return (
            f"FMI structured naming: {bad!r} is not allowed; a name is letters, digits and '_' "
            "(bname = nondigit { digit | nondigit }; '.', '[' and quotes would mean structure)"
        )
    if name in C_KEYWORDS:
        return "it is a C keyword, and the FMU keeps each variable in a C struct field of that name"
    if name.startswith("__") or (name[0] == "_" and name[1:2].isupper()):
        return "C reserves names starting with '__' or '_' and a capital letter, and the FMU keeps it in a C field"
    if name in RESERVED:
        return "'time' is the FMU's independent variable"
    return None


def check_name(name: object, what: str) -> str:
    """``name`` if valid, else :class:`ExportError` naming ``what`` and the rule it breaks."""
    problem = name_problem(name)
    if problem is not None or not isinstance(name, str):
        raise ExportError(f"{what} {name!r} cannot be an FMI variable of the monitor FMU: {problem}; rename it")
    return name


def check_model_identifier(name: object) -> str:
    """The FMU's modelIdentifier: a C function-name prefix and the binary's file name."""
    if not isinstance(name, str) or _BNAME.fullmatch(name) is None or name in C_KEYWORDS:
        raise ExportError(
            f"model name {name!r} is not a valid modelIdentifier: FMI requires a name usable as a C function "
            "prefix and file name (letters, digits and '_', not starting with a digit); e.g. --name Monitor"
        )
    return name
