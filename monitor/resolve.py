"""Bind a spec to its signals: substitute expression-derived signals, order the others.

After resolution the monitors know three things: the formula to lower (expression
signals inlined), the opaque :class:`DerivedSignal` functions to call each step in
dependency order, and the measured signals a sample must provide.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import overload

from pomsrl.monitor import syntax as s
from pomsrl.monitor.derived import DerivedSignal, ExpressionSignal
from pomsrl.monitor.errors import SpecError
from pomsrl.monitor.formula import Formula, parse

Derived = DerivedSignal | ExpressionSignal


@dataclass(frozen=True)
class Resolved:
    """A formula ready for lowering.

    :param formula: the spec with every expression signal substituted.
    :param functions: opaque derived signals to evaluate, each after its inputs.
    :param measured: names a sample must provide, sorted.
    :param original: the spec as given (for subformula names in diagnostics).
    :param nodes: each subformula of ``original`` -> its node in ``formula``.
    """

    formula: Formula
    functions: tuple[DerivedSignal, ...]
    measured: tuple[str, ...]
    original: Formula
    nodes: dict[s.FormulaNode, s.FormulaNode]


@overload
def _substitute(
    node: s.FormulaNode, expressions: dict[str, ExpressionSignal], done: dict[s.Node, s.Node], active: tuple[str, ...]
) -> s.FormulaNode: ...


@overload
def _substitute(
    node: s.Expr, expressions: dict[str, ExpressionSignal], done: dict[s.Node, s.Node], active: tuple[str, ...]
) -> s.Expr: ...


def _substitute(
    node: s.Node, expressions: dict[str, ExpressionSignal], done: dict[s.Node, s.Node], active: tuple[str, ...]
) -> s.Node:
    """``node`` with every expression signal inlined; a formula stays a formula, an expression an expression."""
    if node in done:
        return done[node]
    result: s.Node
    if isinstance(node, s.Signal) and node.name in expressions:
        if node.name in active:
            cycle = " -> ".join((*active, node.name))
            raise SpecError(
                f"derived signals depend on each other in a cycle: {cycle}",
                hint="define each derived signal from measured signals or earlier ones",
            )
        result = _substitute(expressions[node.name].expression, expressions, {}, (*active, node.name))
    elif isinstance(node, (s.Number, s.Signal)):
        result = node
    else:
        changes = {}
        for name in ("operand", "base", "left", "right"):
            child = getattr(node, name, None)
            if child is not None:
                changes[name] = _substitute(child, expressions, done, active)
        result = replace(node, **changes)
    done[node] = result
    return result


def resolve(formula: Formula | str, derived: Iterable[Derived] = ()) -> Resolved:
    """Resolve ``formula`` against ``derived`` signals (SpecError on duplicates or cycles)."""
    if isinstance(formula, str):
        formula = parse(formula)
    if not isinstance(formula, Formula):
        raise SpecError(
            f"expected a Formula or spec text, got {type(formula).__name__}", hint="call monitor.parse(text) first"
        )
    by_name: dict[str, Derived] = {}
    for item in derived:
        if not isinstance(item, (DerivedSignal, ExpressionSignal)):
            raise SpecError(
                f"derived signals must be DerivedSignal or ExpressionSignal, got {type(item).__name__}",
                hint="see monitor.derived",
            )
        if item.name in by_name:
            raise SpecError(f"derived signal {item.name!r} is defined twice", hint="keep one definition per name")
        by_name[item.name] = item
    expressions = {n: d for n, d in by_name.items() if isinstance(d, ExpressionSignal)}
    done: dict[s.Node, s.Node] = {}
    root = _substitute(formula.root, expressions, done, ())
    resolved = Formula(root, formula.text)
    functions = _order_functions(resolved.signals, by_name)
    produced = {f.name for f in functions}
    needed = set(resolved.signals).union(*(f.inputs for f in functions)) - produced
    nodes = {node: _substitute(node, expressions, done, ()) for node in formula.subformulas()}  # each one is in done
    return Resolved(resolved, tuple(functions), tuple(sorted(needed)), formula, nodes)


def _order_functions(used: Iterable[str], by_name: dict[str, Derived]) -> list[DerivedSignal]:
    """Opaque derived signals reachable from ``used``, inputs first (depth-first order).

    An expression signal that an opaque function reads is evaluated in Python too (the
    kernel only sees it inlined in the spec).
    """
    order: list[DerivedSignal] = []
    state: dict[tuple[str, bool], str] = {}

    def visit(name: str, path: Sequence[str]) -> None:
        item = by_name.get(name)
        if item is None:
            return
        # An expression signal may be needed in Python (on a path) and inlined in the spec.
        key = (name, bool(path) or isinstance(item, DerivedSignal))
        if state.get(key) == "done":
            return
        if state.get(key) == "active":
            raise SpecError(
                "derived signals depend on each other in a cycle: " + " -> ".join((*path, name)),
                hint="define each derived signal from measured signals or earlier ones",
            )
        state[key] = "active"
        if isinstance(item, DerivedSignal) or path:
            for dependency in item.inputs:
                visit(dependency, (*path, name))
        state[key] = "done"
        if isinstance(item, DerivedSignal):
            order.append(item)
        elif path:
            order.append(item.as_derived())

    for name in sorted(used):
        visit(name, ())
    return order
