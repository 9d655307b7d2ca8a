"""The typed AST of pSTL: arithmetic expressions, atoms and past-time formulas.

Nodes are frozen dataclasses so that equal subformulas are equal and hashable: the
compiler shares them, and a printed-then-parsed formula compares equal to the original.
The source ``span`` of a node is kept for error carets but excluded from equality.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

Span = tuple[int, int]
_NO_SPAN: Span = (0, 0)


@dataclass(frozen=True)
class Node:
    """Base class of every AST node."""


# --- arithmetic expressions ------------------------------------------------------------


@dataclass(frozen=True)
class Expr(Node):
    """A real-valued expression over signals and numbers."""


@dataclass(frozen=True)
class Number(Expr):
    value: float
    span: Span = field(default=_NO_SPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Signal(Expr):
    name: str
    span: Span = field(default=_NO_SPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Negate(Expr):
    operand: Expr
    span: Span = field(default=_NO_SPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Arithmetic(Expr):
    """``left op right`` with ``op`` one of ``+ - * /``."""

    op: str
    left: Expr
    right: Expr
    span: Span = field(default=_NO_SPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Power(Expr):
    """``base ^ exponent`` with an integer exponent.

    Only integer exponents are allowed so that every evaluator computes the same float:
    the power is expanded into multiplications (``x^3 = (x*x)*x``, ``x^-2 = 1/(x*x)``), which
    numpy, Python and C all round identically, unlike ``pow`` whose vectorised versions differ.
    """

    base: Expr
    exponent: int
    span: Span = field(default=_NO_SPAN, compare=False, repr=False)


# --- formulas --------------------------------------------------------------------------


@dataclass(frozen=True)
class FormulaNode(Node):
    """A pSTL formula node (its robustness is a real number at every sample)."""


COMPARISON_OPERATORS = (">", "<", ">=", "<=")


@dataclass(frozen=True)
class Compare(FormulaNode):
    """An atom: ``left > right`` has robustness ``left - right``, ``left < right`` has ``right - left``.

    ``>=``/``<=`` have the same robustness as ``>``/``<``; they differ only in the Boolean
    reading of a tie at exactly 0 (see docs/pstl.md).

    ``scale`` (written ``scale[c](left > right)``, a positive finite number, 1 when not written)
    divides that margin: the atom's robustness is ``(left - right) / scale``, so its sign, and
    with it the Boolean semantics, is unchanged. It puts atoms in different units on a common
    footing in the min/max of the robustness (docs/pstl.md, "Scaled atoms").
    """

    op: str
    left: Expr
    right: Expr
    scale: float = 1.0
    span: Span = field(default=_NO_SPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Not(FormulaNode):
    operand: FormulaNode
    span: Span = field(default=_NO_SPAN, compare=False, repr=False)


@dataclass(frozen=True)
class And(FormulaNode):
    left: FormulaNode
    right: FormulaNode
    span: Span = field(default=_NO_SPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Or(FormulaNode):
    left: FormulaNode
    right: FormulaNode
    span: Span = field(default=_NO_SPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Implies(FormulaNode):
    left: FormulaNode
    right: FormulaNode
    span: Span = field(default=_NO_SPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Interval:
    """``[low, high]`` in seconds relative to now (``high`` may be ``math.inf``)."""

    low: float
    high: float
    span: Span = field(default=_NO_SPAN, compare=False, repr=False)

    @property
    def bounded(self) -> bool:
        return not math.isinf(self.high)


@dataclass(frozen=True)
class Once(FormulaNode):
    """``once[a,b] f``: f held at some sample in ``[t-b, t-a]`` (max robustness there)."""

    operand: FormulaNode
    interval: Interval | None = None
    span: Span = field(default=_NO_SPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Historically(FormulaNode):
    """``historically[a,b] f``: f held at every sample in ``[t-b, t-a]`` (min robustness)."""

    operand: FormulaNode
    interval: Interval | None = None
    span: Span = field(default=_NO_SPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Since(FormulaNode):
    """``left since[a,b] right``: right held at some t' in ``[t-b, t-a]`` and left ever since."""

    left: FormulaNode
    right: FormulaNode
    interval: Interval | None = None
    span: Span = field(default=_NO_SPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Prev(FormulaNode):
    """``prev f``: f at the previous sample; at the first sample there is none, so -inf."""

    operand: FormulaNode
    span: Span = field(default=_NO_SPAN, compare=False, repr=False)


TEMPORAL = (Once, Historically, Since)


def children(node: Node) -> tuple[Node, ...]:
    """The direct sub-nodes of ``node`` (expressions and formulas), left to right."""
    if isinstance(node, (Number, Signal)):
        return ()
    if isinstance(node, (Negate, Not, Once, Historically, Prev)):
        return (node.operand,)
    if isinstance(node, Power):
        return (node.base,)
    return (node.left, node.right)  # type: ignore[attr-defined]


def walk(node: Node) -> list[Node]:
    """All nodes below and including ``node`` in post-order, without recursion."""
    order: list[Node] = []
    stack: list[tuple[Node, bool]] = [(node, False)]
    while stack:
        current, expanded = stack.pop()
        if expanded:
            order.append(current)
            continue
        stack.append((current, True))
        stack.extend((child, False) for child in reversed(children(current)))
    return order
