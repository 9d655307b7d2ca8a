"""Scaled atoms, ``scale[c](left op right)``: syntax, canonical text, errors, and semantics.

The oracles: the brute-force reference (pstl_reference.py divides each atom's margin by its
scale, as docs/pstl.md defines it), rtamt with the scale written as arithmetic
(``((l - r) / c) > 0.0``), and closed forms. Comparisons are exact (``np.array_equal``).
"""

from __future__ import annotations

import dataclasses
import logging
import random

import numpy as np
import pytest
from pstl_random import SIGNALS, random_formula, random_trace, rtamt_representable, rtamt_robustness, to_rtamt
from pstl_reference import robustness

from pomsrl import monitor
from pomsrl.carfollowing.defaults import DEFAULT_SPEC, UNSCALED_SPEC
from pomsrl.monitor import program as p
from pomsrl.monitor import syntax as s
from pomsrl.monitor.formula import Formula
from pomsrl.monitor.printer import to_text, tree

A = s.Compare(">", s.Signal("a"), s.Number(0.0))


def _scaled(node: s.Compare, scale: float) -> s.Compare:
    return dataclasses.replace(node, scale=scale)


def _unscaled(node: s.Node) -> s.Node:
    """``node`` with every scale removed (the oracle for "satisfaction is unchanged")."""
    if isinstance(node, s.Compare):
        return dataclasses.replace(node, scale=1.0)
    changes = {name: _unscaled(getattr(node, name)) for name in ("operand", "left", "right") if hasattr(node, name)}
    return dataclasses.replace(node, **changes) if isinstance(node, s.FormulaNode) else node


# --- syntax -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, expected, canonical",
    [
        ("scale[15](d_f > d_f_safe)", s.Compare(">", s.Signal("d_f"), s.Signal("d_f_safe"), 15.0), None),
        ("scale[0.85](x<0.85)", s.Compare("<", s.Signal("x"), s.Number(0.85), 0.85), "scale[0.85](x < 0.85)"),
        ("not scale[2](a > 0)", s.Not(_scaled(A, 2.0)), "not scale[2.0](a > 0.0)"),
        ("H[0, 1] scale[2](a > 0)", s.Historically(_scaled(A, 2.0), s.Interval(0.0, 1.0)), None),
        ("scale[2](a > 0) since scale[3](a > 0)", s.Since(_scaled(A, 2.0), _scaled(A, 3.0)), None),
        ("scale[2]((a) > 0) and a > 0", s.And(_scaled(A, 2.0), A), "(scale[2.0](a > 0.0) and (a > 0.0))"),
        ("scale[2]((((a > 0))))", _scaled(A, 2.0), "scale[2.0](a > 0.0)"),
        ("scale[1](a > 0)", A, "(a > 0.0)"),  # a scale of 1 is no scale: x / 1 == x exactly
        ("scale[1e-3](a >= 0)", s.Compare(">=", s.Signal("a"), s.Number(0.0), 1e-3), "scale[0.001](a >= 0.0)"),
    ],
)
def test_scaled_atoms_parse_and_print_canonically(text, expected, canonical):
    formula = monitor.parse(text)
    assert formula.root == expected
    printed = str(formula)
    if canonical is not None:
        assert printed == canonical
    assert monitor.parse(printed) == formula and str(monitor.parse(printed)) == printed


def test_the_scale_is_part_of_the_atom():
    assert monitor.parse("scale[2](a > 0)") != monitor.parse("a > 0")
    assert monitor.parse("scale[2](a > 0)") != monitor.parse("scale[3](a > 0)")
    assert monitor.parse("scale[2](a > 0)") == monitor.parse("scale[2.0]( a>0 )")
    assert "  Compare > (scale 15.0)\n    Signal d_f" in tree(monitor.parse("H[0,1] scale[15](d_f > 1)").root)


def test_printer_round_trips_random_scaled_formulas():
    rng = random.Random(17)
    scaled = 0
    for _ in range(500):
        root = random_formula(rng, 5, scales=True)
        text = to_text(root)
        assert monitor.parse(text).root == root, text
        assert str(monitor.parse(text)) == text
        scaled += "scale[" in text
    assert scaled > 200


def _error(text: str) -> monitor.SpecError:
    with pytest.raises(monitor.SpecError) as info:
        monitor.parse(text)
    return info.value


@pytest.mark.parametrize(
    "text, column, width, message",
    [
        ("scale[0](a > 0)", 7, 1, "a scale must be > 0, got 0"),
        ("scale[0.0e5](a > 0)", 7, 5, "a scale must be > 0"),
        ("scale[1e-400](a > 0)", 7, 6, "a scale must be > 0"),  # underflows to 0
        ("scale[-2](a > 0)", 7, 2, "a scale must be a positive number"),
        ("scale[x](a > 0)", 7, 1, "expected a number (the scale) but found 'x'"),
        ("scale[inf](a > 0)", 7, 3, "a scale must be finite"),
        ("scale[1e999](a > 0)", 7, 5, "out of range"),
        ("scale[](a > 0)", 7, 1, "expected a number (the scale) but found ']'"),
        ("scale[2, 3](a > 0)", 8, 1, "expected ']' closing the scale"),
        ("scale(a > 0)", 6, 1, "expected '[' with the scale after 'scale'"),
        ("scale > 0", 7, 1, "expected '[' with the scale"),  # 'scale' is reserved
        ("scale[2] a > 0", 10, 1, "expected '(' with the atom"),
        ("scale[2](a + 1)", 10, 5, "scale applies to one atom (a comparison), not to a number-valued"),
        ("scale[2](a) > 0", 10, 1, "not to a number-valued expression"),
        ("scale[2](a > 0 and b > 0)", 10, 15, "not to 'and'"),
        ("scale[2](once(a > 0))", 10, 11, "not to 'once'"),
        ("scale[2](scale[3](a > 0))", 10, 15, "already scaled"),
        ("scale[2](scale[1](a > 0))", 10, 15, "already scaled"),
        ("scale[2](a > 0) > 1", 17, 1, "a scaled atom is a formula, not a number"),
        ("scale[2](a > 0) * 3 > 1", 17, 1, "cannot be followed by '*'"),
        ("scale[2](a > 0", 9, 1, "unbalanced parenthesis"),
    ],
)
def test_bad_scales_have_a_caret_and_a_hint(text, column, width, message):
    error = _error(text)
    assert message in error.message, str(error)
    assert (error.line, error.column, error.end - error.start) == (1, column, width), str(error)
    assert error.hint
    assert str(error).splitlines()[2] == "  " + " " * (column - 1) + "^" * width


def test_the_scale_hint_shows_the_syntax():
    assert "scale[15](d_f > d_f_safe)" in _error("scale[0](a > 0)").hint
    assert "scale each atom" in _error("scale[2](a > 0 and b > 0)").hint
    assert "put the whole comparison inside" in _error("scale[2](a) > 0").hint


def test_scales_leave_horizon_and_signals_unchanged():
    unscaled, default = monitor.parse(UNSCALED_SPEC), monitor.parse(DEFAULT_SPEC)
    assert default.horizon() == unscaled.horizon() == 4.0
    assert default.horizon_steps(0.1) == 40
    assert default.signals == unscaled.signals
    assert _unscaled(default.root) == unscaled.root  # the unscaled formula, scales added
    scales = {n.scale for n in s.walk(default.root) if isinstance(n, s.Compare)}
    assert scales == {15.0, 0.85}


# --- semantics ----------------------------------------------------------------------------


def test_a_scaled_atom_is_its_margin_divided_by_the_scale():
    rng = np.random.default_rng(3)
    trace = {"a": rng.normal(size=200) * 40, "b": rng.normal(size=200), "c": np.round(rng.normal(size=200), 1)}
    a, b, c = trace["a"], trace["b"], trace["c"]
    with np.errstate(all="ignore"):
        assert np.array_equal(monitor.evaluate("scale[0.3](a - b > c)", trace, 0.1), (a - b - c) / 0.3)
        assert np.array_equal(monitor.evaluate("scale[0.85](a <= c)", trace, 0.1), (c - a) / 0.85)
        scaled = np.minimum((a - b) / 15.0, (0.85 - c) / 0.85)
        window = np.lib.stride_tricks.sliding_window_view(np.concatenate([np.full(20, np.inf), scaled]), 21)
        closed = window.min(axis=1)
    spec = "historically[0, 2](scale[15](a > b) and scale[0.85](c < 0.85))"
    assert np.array_equal(monitor.evaluate(spec, trace, 0.1), closed)
    m = monitor.OnlineMonitor(spec, 0.1)
    assert np.array_equal([m.update({k: v[i] for k, v in trace.items()}) for i in range(200)], closed)


def test_a_scaled_atom_beside_its_unscaled_twin():
    trace = {"a": np.array([3.0, -1.5, 0.0, np.inf, -np.inf])}
    spec = "(a > 0) and not scale[3](a > 0) or scale[0.5](0 < a)"
    expected = np.maximum(np.minimum(trace["a"], -trace["a"] / 3), trace["a"] / 0.5)
    assert np.array_equal(monitor.evaluate(spec, trace, 1.0), expected)


def _cases(seed: int, count: int):
    rng = random.Random(seed)
    made = 0
    while made < count:
        root = random_formula(rng, rng.randint(1, 4), scales=True)
        if all(n.scale == 1.0 for n in s.walk(root) if isinstance(n, s.Compare)):
            continue
        trace = random_trace(rng, rng.randint(1, 25))
        try:
            offline = monitor.evaluate(Formula(root), trace, 1.0)
        except monitor.SignalError:  # inf - inf in an atom: refused by policy
            continue
        made += 1
        yield root, trace, offline


def test_online_batch_offline_and_reference_agree_exactly_with_scales():
    for number, (root, trace, offline) in enumerate(_cases(seed=11, count=300)):
        formula = Formula(root)
        assert np.array_equal(offline, np.array(robustness(root, trace))), str(formula)
        n = len(trace["a"])
        m = monitor.OnlineMonitor(formula, 1.0)
        online = [m.update({k: v[i] for k, v in trace.items()}) for i in range(n)]
        assert np.array_equal(online, offline), str(formula)
        if number % 5 == 0:  # the batched kernel on a few: 3 monitors, the same trace shifted
            traces = [{k: v + shift for k, v in trace.items()} for shift in (0.0, 0.5, -2.0)]
            batch = monitor.BatchMonitor(formula, 1.0, 3)
            rows = [batch.update({k: np.array([tr[k][t] for tr in traces]) for k in SIGNALS}) for t in range(n)]
            expected = [robustness(root, tr) for tr in traces]
            assert np.array_equal(np.array(rows).T, np.array(expected)), str(formula)


def test_against_rtamt_with_scales_written_as_arithmetic():
    pytest.importorskip("rtamt")
    logging.getLogger().setLevel(logging.ERROR)
    compared = 0
    for root, trace, offline in _cases(seed=12, count=60):
        if not rtamt_representable(root):
            continue
        theirs = rtamt_robustness(root, trace)
        assert np.array_equal(theirs, offline), (to_rtamt(root), theirs, offline)
        compared += 1
    assert compared > 40


def test_scales_never_change_a_verdict():
    checked = 0
    for root, trace, offline in _cases(seed=13, count=300):
        unscaled = monitor.evaluate(Formula(_unscaled(root)), trace, 1.0)  # type: ignore[arg-type]
        assert np.array_equal(np.sign(offline), np.sign(unscaled)), str(Formula(root))
        assert np.array_equal(offline >= 0, unscaled >= 0)
        checked += len(offline)
    assert checked > 2000


def test_unscaled_programs_are_unchanged_and_a_scale_is_one_division():
    unscaled = p.lower(monitor.parse(UNSCALED_SPEC), 0.1)
    assert p.DIV not in unscaled.code[:, 0]
    scaled = p.lower(monitor.parse("scale[4](a > b)"), 0.1)
    assert scaled.code[:, 0].tolist() == [p.LOAD, p.LOAD, p.SUB, p.CONST, p.DIV, p.CHECK]
    assert scaled.consts.tolist() == [4.0]


def test_a_nan_atom_is_named_with_its_scale():
    for spec in ("scale[2](a - b > 0)",):
        with pytest.raises(monitor.SignalError, match=r"atom scale\[2.0\]\(\(a - b\) > 0.0\) evaluates to NaN"):
            monitor.OnlineMonitor(spec, 0.1).update({"a": np.inf, "b": np.inf})
        with pytest.raises(monitor.SignalError, match=r"atom scale\[2.0\]\(\(a - b\) > 0.0\) is NaN at sample 1"):
            monitor.evaluate(spec, {"a": np.array([1.0, np.inf]), "b": np.array([0.0, np.inf])}, 0.1)


def test_subformulas_are_keyed_by_the_scaled_text():
    m = monitor.OnlineMonitor("historically[0, 0.1](scale[4](a > 1))", 0.1)
    m.update({"a": 3.0})
    assert m.subformulas() == {"scale[4.0](a > 1.0)": 0.5, "historically[0.0, 0.1] scale[4.0](a > 1.0)": 0.5}


def test_the_exported_fmu_computes_scaled_atoms_float_for_float(tmp_path):
    fmpy = pytest.importorskip("fmpy")
    from pomsrl.app.monitor_fmu import ExportConfig, export_monitor_fmu

    spec = "historically[0, 0.5](scale[15](a > b) and scale[0.85](c < 0.85))"
    build = export_monitor_fmu(ExportConfig(spec, 0.1, tmp_path / "Scaled.fmu", fmi_versions=(2,))).builds[0]
    rng = np.random.default_rng(0)
    n = 60
    trace = {"a": rng.normal(size=n) * 20, "b": rng.normal(size=n), "c": rng.normal(size=n)}
    table = np.array(
        list(zip(np.arange(n) * 0.1, trace["a"], trace["b"], trace["c"], strict=True)),
        dtype=[("time", float), ("a", float), ("b", float), ("c", float)],
    )
    result = fmpy.simulate_fmu(str(build.path), stop_time=n * 0.1, output_interval=0.1, input=table, output=["rho"])
    assert np.array_equal(result["rho"][1 : n + 1], monitor.evaluate(spec, trace, 0.1))
