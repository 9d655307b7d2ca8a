"""Random pSTL formulas and traces for differential and property tests (seeded, stdlib only)."""

from __future__ import annotations

import math
import random

import numpy as np

from pomsrl.monitor import syntax as s

SIGNALS = ("a", "b", "c")


def random_expr(rng: random.Random, depth: int) -> s.Expr:
    roll = rng.random()
    if depth <= 0 or roll < 0.45:
        # Non-negative literals: the parser reads "-1" as Negate(Number(1)).
        return s.Signal(rng.choice(SIGNALS)) if rng.random() < 0.7 else s.Number(round(rng.uniform(0, 2), 1))
    if roll < 0.55:
        return s.Negate(random_expr(rng, depth - 1))
    if roll < 0.65:
        return s.Power(random_expr(rng, depth - 1), rng.choice((2, 3)))
    return s.Arithmetic(rng.choice("+-*"), random_expr(rng, depth - 1), random_expr(rng, depth - 1))


def random_interval(rng: random.Random, max_steps: int) -> s.Interval | None:
    roll = rng.random()
    if roll < 0.2:
        return None
    low = rng.randint(0, max_steps) if rng.random() < 0.6 else 0
    if roll < 0.35:
        return s.Interval(float(low), math.inf)
    return s.Interval(float(low), float(low + rng.randint(0, max_steps)))


SCALES = (0.1, 0.3, 0.85, 2.0, 3.0, 15.0, 1e-3, 7e5)
"""Scales of ``scale[c](...)`` atoms: ones whose division rounds (0.3, 0.85, 3, ...) and extremes."""


def random_formula(
    rng: random.Random,
    depth: int,
    *,
    negation: bool = True,
    max_steps: int = 5,
    arithmetic: bool = True,
    scales: bool = False,
) -> s.FormulaNode:
    """A random formula; ``negation=False`` keeps it monotone in every signal; ``scales=True``
    gives about half of the atoms a ``scale[c]``."""
    if depth <= 0 or rng.random() < 0.2:
        scale = rng.choice(SCALES) if scales and rng.random() < 0.5 else 1.0
        if arithmetic:
            return s.Compare(rng.choice(s.COMPARISON_OPERATORS), random_expr(rng, 2), random_expr(rng, 1), scale)
        return s.Compare(">", s.Signal(rng.choice(SIGNALS)), s.Number(round(rng.uniform(0, 1), 1)), scale)
    kinds = ["and", "or", "once", "hist", "since", "prev"] + (["not", "implies"] if negation else [])
    kind = rng.choice(kinds)
    sub = lambda: random_formula(
        rng,
        depth - 1,
        negation=negation,
        max_steps=max_steps,
        arithmetic=arithmetic,
        scales=scales,
    )
    if kind == "and":
        return s.And(sub(), sub())
    if kind == "or":
        return s.Or(sub(), sub())
    if kind == "implies":
        return s.Implies(sub(), sub())
    if kind == "not":
        return s.Not(sub())
    if kind == "prev":
        return s.Prev(sub())
    if kind == "once":
        return s.Once(sub(), random_interval(rng, max_steps))
    if kind == "hist":
        return s.Historically(sub(), random_interval(rng, max_steps))
    return s.Since(sub(), sub(), random_interval(rng, max_steps))


def random_trace(rng: random.Random, n: int) -> dict[str, np.ndarray]:
    """Signals with repeated values (ties) and the odd infinity, never NaN."""
    generator = np.random.default_rng(rng.randrange(2**32))
    trace = {}
    for name in SIGNALS:
        values = np.round(generator.normal(size=n), rng.choice((0, 1, 3)))
        trace[name] = values
    return trace


def to_rtamt(node: s.Node) -> str:
    """rtamt's text for a formula whose bounds are in steps (rtamt's default period 1 s).

    Mapping: ``prev f`` -> ``once[1:1] f`` (rtamt's ``prev`` is +inf at t = 0, ours -inf: the
    strong previous); unary minus -> ``0 - x``; ``x^n`` -> products; ``[a, inf]`` -> the
    unbounded operator when a = 0, else not representable (the caller avoids it).
    """
    if isinstance(node, s.Number):
        return repr(node.value)
    if isinstance(node, s.Signal):
        return node.name
    if isinstance(node, s.Negate):
        return f"(0.0 - {to_rtamt(node.operand)})"
    if isinstance(node, s.Power):
        return "(" + " * ".join([to_rtamt(node.base)] * node.exponent) + ")"
    if isinstance(node, s.Compare) and node.scale != 1.0:
        # scale[c](l > r) is (l - r) / c; rtamt's 'x > 0.0' is x - 0.0, the same float
        left, right = (node.left, node.right) if node.op in (">", ">=") else (node.right, node.left)
        return f"((({to_rtamt(left)} - {to_rtamt(right)}) / {node.scale!r}) > 0.0)"
    if isinstance(node, (s.Arithmetic, s.Compare)):
        return f"({to_rtamt(node.left)} {node.op} {to_rtamt(node.right)})"
    if isinstance(node, s.Not):
        return f"(not {to_rtamt(node.operand)})"
    if isinstance(node, (s.And, s.Or, s.Implies)):
        op = {s.And: "and", s.Or: "or", s.Implies: "->"}[type(node)]
        return f"({to_rtamt(node.left)} {op} {to_rtamt(node.right)})"
    if isinstance(node, s.Prev):
        return f"(once[1:1] {to_rtamt(node.operand)})"
    name = {s.Once: "once", s.Historically: "historically", s.Since: "since"}[type(node)]
    interval = (
        ""
        if node.interval is None or not node.interval.bounded
        # type: ignore[attr-defined]
        else (f"[{int(node.interval.low)}:{int(node.interval.high)}]")
    )  # type: ignore[attr-defined]
    if isinstance(node, s.Since):
        return f"({to_rtamt(node.left)} since{interval} {to_rtamt(node.right)})"
    return f"({name}{interval} {to_rtamt(node.operand)})"  # type: ignore[attr-defined]


def rtamt_representable(node: s.Node) -> bool:
    """rtamt has no ``[a, inf)`` with a > 0."""
    for sub in s.walk(node):
        interval = getattr(sub, "interval", None)
        if interval is not None and not interval.bounded and interval.low > 0:
            return False
    return True


def rtamt_robustness(node: s.Node, trace: dict[str, np.ndarray]) -> np.ndarray:
    """rtamt's discrete-time online robustness of ``node`` at every sample of ``trace`` (an
    independent STL implementation; ``node`` must be :func:`rtamt_representable`)."""
    import rtamt

    spec = rtamt.StlDiscreteTimeSpecification()
    for name in (*SIGNALS, "out"):
        spec.declare_var(name, "float")
    spec.spec = "out = " + to_rtamt(node)
    spec.parse()
    return np.array([spec.update(i, [(k, float(trace[k][i])) for k in SIGNALS]) for i in range(len(trace["a"]))])
