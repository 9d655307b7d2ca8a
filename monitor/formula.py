"""The public :class:`Formula`: a parsed spec with its source text, signals and horizon."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

from pomsrl.monitor import syntax as s
from pomsrl.monitor.errors import SpecError
from pomsrl.monitor.parser import parse_node
from pomsrl.monitor.printer import to_text

MAX_STEPS = 10**7
"""Longest bound in steps: window state takes 16 bytes per step per monitor."""

STEP_TOLERANCE = 1e-9
"""Relative slack when checking that a bound in seconds is a whole number of steps."""


def to_steps(seconds: float, dt: float, text: str = "", span: s.Span = (0, 0)) -> int:
    """``seconds / dt`` as an int; SpecError (caret at ``span``) when it is not a whole number."""
    ratio = seconds / dt
    if not math.isfinite(ratio) or ratio > MAX_STEPS:
        raise SpecError(
            f"bound {seconds:g} s is {ratio:g} steps of dt = {dt:g} s (most {MAX_STEPS:g})",
            text,
            *span,
            hint="use a shorter interval or a larger dt",
        )
    steps = round(ratio)
    if abs(steps * dt - seconds) > STEP_TOLERANCE * max(1.0, abs(seconds)):
        raise SpecError(
            f"bound {seconds:g} s is not a multiple of dt = {dt:g} s",
            text,
            *span,
            hint=f"use a multiple of {dt:g}, e.g. {steps * dt:g}",
        )
    return steps


def check_dt(dt: float) -> float:
    """Reject a step size that is not a positive finite number."""
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise SpecError(
            f"dt must be a positive number of seconds, got {dt!r}", hint="pass the co-simulation step, e.g. dt=0.1"
        )
    return float(dt)


@dataclass(frozen=True)
class Formula:
    """A parsed pSTL spec. Equal formulas have equal ASTs (the text is not compared).

    ``str(formula)`` is the canonical text, which parses back to an equal formula.
    """

    root: s.FormulaNode
    text: str = field(default="", compare=False)

    def __str__(self) -> str:
        return to_text(self.root)

    @property
    def signals(self) -> frozenset[str]:
        """Names of all signals the spec reads (measured or derived)."""
        return frozenset(n.name for n in s.walk(self.root) if isinstance(n, s.Signal))

    def subformulas(self) -> list[s.FormulaNode]:
        """Every distinct formula node, children before parents (the root is last)."""
        seen: dict[s.FormulaNode, None] = {}
        for node in s.walk(self.root):
            if isinstance(node, s.FormulaNode):
                seen.setdefault(node, None)
        return list(seen)

    def horizon(self, dt: float | None = None) -> float:
        """hrz(phi) in seconds per DESIGN.md (``math.inf`` if any operator is unbounded).

        ``and``/``or`` take the max of their operands (the paper prints min for ``and``: a
        typo, the max is what makes the history long enough). ``prev`` looks back one step,
        so a spec with ``prev`` needs ``dt``.
        """
        values: dict[s.Node, float] = {}
        for node in s.walk(self.root):
            if isinstance(node, s.Expr):
                continue
            sub = [values[c] for c in s.children(node) if isinstance(c, s.FormulaNode)]
            if isinstance(node, s.Compare):
                values[node] = 0.0
            elif isinstance(node, s.Prev):
                if dt is None:
                    raise SpecError(
                        "the horizon of 'prev' is one step: pass dt", self.text, *node.span, hint="call horizon(dt=...)"
                    )
                values[node] = check_dt(dt) + sub[0]
            elif isinstance(node, s.TEMPORAL):
                interval = node.interval
                values[node] = (math.inf if interval is None else interval.high) + max(sub)
            else:
                values[node] = max(sub)
        return values[self.root]

    def horizon_steps(self, dt: float) -> int:
        """hrz(phi) in steps of ``dt``; SpecError at the first unbounded operator.

        The h-MDP history holds ``horizon_steps(dt) + 1`` samples.
        """
        dt = check_dt(dt)
        self.require_bounded()
        steps: dict[s.Node, int] = {}
        for node in s.walk(self.root):
            if isinstance(node, s.Expr):
                continue
            sub = [steps[c] for c in s.children(node) if isinstance(c, s.FormulaNode)]
            if isinstance(node, s.Compare):
                steps[node] = 0
            elif isinstance(node, s.Prev):
                steps[node] = 1 + sub[0]
            elif isinstance(node, s.TEMPORAL):
                interval = node.interval
                if interval is None:
                    raise AssertionError(f"unbounded {type(node).__name__} after require_bounded()")
                steps[node] = to_steps(interval.high, dt, self.text, interval.span) + max(sub)
            else:
                steps[node] = max(sub)
        return steps[self.root]

    def require_bounded(self) -> None:
        """SpecError with a caret at the first operator whose window is unbounded.

        The h-MDP needs a finite history, so specs used for training must bound every
        historically/once/since, e.g. ``historically[0, 2]``.
        """
        for node in s.walk(self.root):
            if isinstance(node, s.TEMPORAL):
                interval = node.interval
                if interval is None or not interval.bounded:
                    start, _ = node.span
                    raise SpecError(
                        "unbounded operator where a bounded horizon is required",
                        self.text,
                        start,
                        start + _keyword_length(self.text, start),
                        hint="give it a finite interval in seconds, e.g. historically[0, 2](...)",
                    )


def _keyword_length(text: str, start: int) -> int:
    end = start
    while end < len(text) and (text[end].isalnum() or text[end] == "_"):
        end += 1
    return max(1, end - start)


def parse(text: str, *, signals: Iterable[str] | None = None, dt: float | None = None) -> Formula:
    """Parse a pSTL spec.

    :param signals: if given, every name in the spec must be one of these (measured and
        derived); an unknown name is a SpecError listing the known ones.
    :param dt: if given, every interval bound must be a multiple of it (checked here so the
        error points into the text; the monitors check again with their own dt).
    """
    formula = Formula(parse_node(text, signals), text)
    if dt is not None:
        check_intervals(formula, check_dt(dt))
    return formula


def check_intervals(formula: Formula, dt: float) -> None:
    """SpecError at the first interval bound that is not a multiple of ``dt``."""
    for node in s.walk(formula.root):
        interval = getattr(node, "interval", None)
        if interval is not None:
            to_steps(interval.low, dt, formula.text, interval.span)
            if interval.bounded:
                to_steps(interval.high, dt, formula.text, interval.span)
