"""The pSTL language: parsing, printing, precedence, aliases, errors with carets, horizon."""

from __future__ import annotations

import math
import random

import pytest
from pstl_random import random_formula

from pomsrl import monitor
from pomsrl.carfollowing.defaults import PAPER_SPEC
from pomsrl.monitor import syntax as s
from pomsrl.monitor.formula import Formula
from pomsrl.monitor.printer import to_text

A, B = s.Compare(">", s.Signal("a"), s.Number(0.0)), s.Compare(">", s.Signal("b"), s.Number(0.0))


def test_default_spec_ast_and_horizon():
    formula = monitor.parse(PAPER_SPEC)
    inner = s.And(
        s.Compare(">", s.Signal("d_f"), s.Signal("d_f_safe")),
        s.Once(s.Compare(">", s.Signal("d_b"), s.Signal("d_b_safe")), s.Interval(0.0, 2.0)),
    )
    assert formula.root == s.Historically(inner, s.Interval(0.0, 2.0))
    assert formula.horizon() == 4.0
    assert formula.horizon_steps(0.1) == 40  # the h-MDP history is 41 samples (DESIGN.md)
    assert formula.signals == {"d_f", "d_f_safe", "d_b", "d_b_safe"}


def test_horizon_uses_max_for_and_not_the_papers_min():
    formula = monitor.parse("once[0, 3](a > 0) and historically[1, 1](b > 0)")
    assert formula.horizon() == 3.0
    assert monitor.parse("(a > 0) since[1, 2] once[0, 1](b > 0)").horizon() == 3.0
    assert monitor.parse("prev prev (a > 0)").horizon(dt=0.5) == 1.0
    assert monitor.parse("once (a > 0)").horizon() == math.inf


@pytest.mark.parametrize(
    "text, expected",
    [
        ("a > 0 and b > 0 or a > 0", s.Or(s.And(A, B), A)),
        ("a > 0 -> b > 0 -> a > 0", s.Implies(A, s.Implies(B, A))),
        ("not a > 0 and b > 0", s.And(s.Not(A), B)),
        ("H a > 0 since b > 0", s.Since(s.Historically(A), B)),
        ("A[0,1] a > 0", s.Historically(A, s.Interval(0.0, 1.0))),
        ("O[0:1] a > 0", s.Once(A, s.Interval(0.0, 1.0))),
        ("P a > 0 S[1, inf] b > 0", s.Since(s.Once(A), B, s.Interval(1.0, math.inf))),
        ("prev(a > 0)", s.Prev(A)),
        (
            "(a + 1) * 2 > -b ^ 2",
            s.Compare(
                ">",
                s.Arithmetic("*", s.Arithmetic("+", s.Signal("a"), s.Number(1.0)), s.Number(2.0)),
                s.Negate(s.Power(s.Signal("b"), 2)),
            ),
        ),
        (
            "a - b - 1 < 0",
            s.Compare(
                "<", s.Arithmetic("-", s.Arithmetic("-", s.Signal("a"), s.Signal("b")), s.Number(1.0)), s.Number(0.0)
            ),
        ),
    ],
)
def test_precedence_and_aliases(text, expected):
    assert monitor.parse(text).root == expected


def test_printer_round_trips_random_formulas():
    rng = random.Random(7)
    for _ in range(500):
        root = random_formula(rng, 5)
        text = to_text(root)
        assert monitor.parse(text).root == root, text
        assert str(monitor.parse(text)) == text


def _error(text: str, **kwargs) -> monitor.SpecError:
    with pytest.raises(monitor.SpecError) as info:
        monitor.parse(text, **kwargs)
    return info.value


@pytest.mark.parametrize(
    "text, column, width, message, hint",
    [
        ("always[0,1](a > 0)", 1, 6, "unknown operator 'always'", "past-time"),
        ("(a > 0", 1, 1, "unbalanced parenthesis", "close the '('"),
        ("a > 0)", 6, 1, "unexpected ')'", ""),
        ("once[2, 1](a > 0)", 5, 6, "lower bound 2 > upper bound 1", "a <= b"),
        ("a > 0 && b > 0", 7, 2, "unexpected '&&'", "'and'"),
        ("a > 0 and", 10, 1, "found the end of the spec", ""),
        ("x ^ 0.5 > 1", 5, 3, "exponent 0.5", "integer"),
        ("once[-1, 1](a > 0)", 6, 1, "bounds must be >= 0", ""),
        ("a $ 1", 3, 1, "unexpected character '$'", ""),
        ("a", 1, 1, "number-valued expression is used where a formula", "compare"),
        ("(a > 0) + 1 > 0", 2, 5, "formula is used where a number-valued", ""),
        ("1 < a < 2", 7, 1, "chained comparisons", "a < x and x < b"),
    ],
)
def test_errors_have_position_caret_and_hint(text, column, width, message, hint):
    error = _error(text)
    assert error.line == 1 and error.column == column, str(error)
    assert message in error.message
    assert hint in error.hint
    lines = str(error).splitlines()
    assert lines[0].startswith(f"1:{column}: ")
    assert lines[2] == "  " + " " * (column - 1) + "^" * width, str(error)


def test_empty_spec():
    error = _error("   ")
    assert error.message == "empty spec" and error.column == 4


def test_unknown_signal_lists_the_known_ones():
    error = _error("d_f > d_fsafe", signals=["d_f", "d_f_safe"])
    assert error.message == "unknown signal 'd_fsafe'"
    assert error.hint == "known signals: d_f, d_f_safe"
    assert (error.column, error.end - error.start) == (7, 7)


def test_bound_not_a_multiple_of_dt_points_at_the_interval():
    error = _error("a > 0 and\n  once[0, 0.25](b > 0)", dt=0.1)
    assert (error.line, error.column) == (2, 7)
    assert "0.25 s is not a multiple of dt = 0.1 s" in error.message
    assert monitor.parse("once[0, 0.3](b > 0)", dt=0.1).horizon_steps(0.1) == 3


def test_unbounded_operator_rejected_where_a_horizon_is_required():
    formula = monitor.parse("historically[0, 2](a > 0) and once (b > 0)")
    with pytest.raises(monitor.SpecError) as info:
        formula.horizon_steps(0.1)
    assert info.value.column == 31 and "bounded horizon" in info.value.message
    assert (info.value.end - info.value.start) == 4  # the caret covers 'once'


def test_deep_input_is_a_spec_error_not_a_recursion_error():
    assert "nested too deeply" in _error("(" * 100_000 + "a > 0" + ")" * 100_000).message
    assert "nested too deeply" in _error("not " * 10_000 + "a > 0").message
    assert "too deep" in _error(" and ".join(["a > 0"] * 1000)).message
    assert "nested too deeply" in _error("-" * 5000 + "a > 0").message


def test_formula_equality_ignores_text_and_spans():
    assert monitor.parse("a>0") == monitor.parse("(a > 0.0)")
    assert isinstance(monitor.parse("a>0"), Formula)
    assert hash(monitor.parse("a>0").root) == hash(monitor.parse(" a >  0 ").root)


def test_absurd_bounds_are_spec_errors():
    for text in ("once[0, 1e308](a > 0)", "historically[1e7, inf](a > 0)"):
        with pytest.raises(monitor.SpecError, match=r"steps of dt = 0.1 s \(most 1e\+07\)"):
            monitor.OnlineMonitor(text, 0.1)
