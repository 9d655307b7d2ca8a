"""Derived signals as C for the monitor FMU: parameters, C signals, and expressions turned into C.

Why: the FMU runs no Python, so every derived signal the spec reads must be C. An
:class:`~pomsrl.monitor.derived.ExpressionSignal` is inlined into the kernel's program as it
is online; an expression that a C signal reads is printed as C here, in the operation order
of the kernel's lowering (powers as products), so it rounds exactly as the online monitor's
Python version does. Anything else (CasADi-derived distances) arrives as a :class:`CSignal`
whose source some generator wrote (:mod:`pomsrl.monitor.fmu.casadi_c`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pomsrl.monitor import syntax as s


@dataclass(frozen=True)
class CParameter:
    """An FMU parameter that C signals read (fixed, Real, ``initial="exact"``).

    :param name: the FMI variable name.
    :param start: its start value (e.g. read from a scenario).
    :param unit: its unit, or None.
    :param description: one line for the model description.
    :param minimum: the value must be above this (``>=`` when ``inclusive``), checked when
        the FMU leaves initialisation mode; None: no rule.
    """

    name: str
    start: float
    unit: str | None = None
    description: str = ""
    minimum: float | None = None
    inclusive: bool = True

    @property
    def rule(self) -> str | None:
        """The rule as text (``">= 0"``), or None."""
        if self.minimum is None:
            return None
        return f"{'>=' if self.inclusive else '>'} {self.minimum:g}"


@dataclass(frozen=True)
class CSignal:
    """A derived signal evaluated by C code compiled into the FMU.

    :param name: the name the spec uses, e.g. ``"d_f_safe"``.
    :param arguments: what the C function reads, in order: signal names (measured or derived)
        and names of ``parameters``.
    :param parameters: the FMU parameters among the arguments.
    :param source: C code defining ``static double <symbol>(const double *x)``; signals that
        share one source (one code generator) carry the same text, written once.
    :param symbol: the C function.
    :param description: one line for the model description.
    """

    name: str
    arguments: tuple[str, ...]
    parameters: tuple[CParameter, ...]
    source: str
    symbol: str
    description: str = ""

    @property
    def inputs(self) -> tuple[str, ...]:
        """The signals it reads (its arguments that are not parameters)."""
        names = {p.name for p in self.parameters}
        return tuple(a for a in self.arguments if a not in names)


def c_number(value: float) -> str:
    """An exact C99 literal of a double (hexadecimal floats round-trip every bit)."""
    if math.isnan(value):
        return "NAN"
    if math.isinf(value):
        return "INFINITY" if value > 0 else "(-INFINITY)"
    return f"({float(value).hex()})" if value < 0 else float(value).hex()


def c_expression(node: s.Expr, names: dict[str, str]) -> str:
    """C text of an arithmetic expression, with ``names`` mapping signals to C expressions."""
    if isinstance(node, s.Number):
        return c_number(node.value)
    if isinstance(node, s.Signal):
        return names[node.name]
    if isinstance(node, s.Negate):
        return f"(-{c_expression(node.operand, names)})"
    if isinstance(node, s.Power):
        if node.exponent == 0:
            return "1.0"
        base = c_expression(node.base, names)
        product = base
        for _ in range(abs(node.exponent) - 1):
            product = f"({product} * {base})"
        return f"(1.0 / {product})" if node.exponent < 0 else product
    if isinstance(node, s.Arithmetic):
        return f"({c_expression(node.left, names)} {node.op} {c_expression(node.right, names)})"
    raise TypeError(f"not an arithmetic expression: {node!r}")
