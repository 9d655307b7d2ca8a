"""Clause attribution: which top-level clause determines rho, in the API and in ``spec eval --clauses``.

Oracles: hand-counted traces, the identity "rho = min over the clauses' contributions" checked
exactly against ``monitor.evaluate`` on random conjunctions, and, for the named specs, IDM
traces of the default scenario written by ``pomsrl simulate``.
"""

from __future__ import annotations

import json
import random

import numpy as np
import pytest
from pstl_random import random_formula, random_trace

from pomsrl import monitor
from pomsrl.app.cli import main
from pomsrl.carfollowing.defaults import DEFAULT_SPEC, SPECS, UNSCALED_SPEC
from pomsrl.carfollowing.safety import SafeDistanceParams, safe_distance_signals
from pomsrl.monitor import syntax as s
from pomsrl.monitor.clauses import TIE_RULE, top_level_clauses
from pomsrl.monitor.formula import Formula
from pomsrl.monitor.printer import to_text
from pomsrl.monitor.traces import load_trace


def test_top_level_clauses_strip_the_outer_historically_and_flatten_the_and_chain():
    wrappers, clauses = top_level_clauses("H[0, 1] historically[0, 2]((a > 0 and b > 0) and (c > 0 and a > 0))")
    assert [w.interval for w in wrappers] == [s.Interval(0.0, 1.0), s.Interval(0.0, 2.0)]
    assert [to_text(c) for c in clauses] == ["(a > 0.0)", "(b > 0.0)", "(c > 0.0)"]  # equal clauses count once
    wrappers, clauses = top_level_clauses("a > 0 and once[0, 1](b > 0 and c > 0)")
    assert wrappers == () and [to_text(c) for c in clauses] == ["(a > 0.0)", "once[0.0, 1.0] ((b > 0.0) and (c > 0.0))"]
    _, clauses = top_level_clauses(UNSCALED_SPEC)
    assert [to_text(c) for c in clauses] == [
        "(d_f > d_f_safe)",
        "once[0.0, 2.0] d_b > d_b_safe",
        "(lat_offset < 0.85)",
        "(lat_offset > (-0.85))",
    ]


@pytest.mark.parametrize(
    "text, top, column",
    [
        ("a > 0 or b > 0", "an 'or'", 1),
        ("historically[0, 1](a > 0 -> b > 0)", "an implication", 20),
        ("H[0, 1] once[0, 1](a > 0 and b > 0)", "a 'once'", 9),
        ("not (a > 0 and b > 0)", "a 'not'", 1),
        ("(a > 0) since (b > 0)", "a 'since'", 1),
        ("historically[0, 2](x > 1)", "a single atom (one clause", 20),
    ],
)
def test_other_shapes_are_refused_with_a_clear_message(text, top, column):
    with pytest.raises(monitor.SpecError) as info:
        monitor.clause_shares(text, {"a": np.zeros(3), "b": np.zeros(3), "x": np.zeros(3)}, 0.1)
    error = info.value
    assert "clause attribution needs a conjunction" in error.message and f"the top is {top}" in error.message
    assert error.column == column and "c1 and c2" in error.hint


def test_hand_counted_shares_with_a_tie():
    trace = {"a": np.array([3.0, 1, 2, 0, 5, 1]), "b": np.array([1.0, 2, 2, 4, 0, 3])}
    # rho is decided by b, a, (tie), a, b, a
    result = monitor.clause_attribution("a > 0 and b > 0", trace, 0.1)
    assert result.clauses == ("(a > 0.0)", "(b > 0.0)") and result.samples == 6
    assert result.share == (3.5 / 6, 2.5 / 6)
    assert result.attains == (4 / 6, 3 / 6)
    assert result.alone == (3 / 6, 2 / 6)
    assert result.tied == 1 / 6
    assert monitor.clause_shares("a > 0 and b > 0", trace, 0.1) == {"(a > 0.0)": 3.5 / 6, "(b > 0.0)": 2.5 / 6}
    record = result.to_dict()
    assert record["tie_rule"] == TIE_RULE and record["clauses"][0] == {
        "clause": "(a > 0.0)",
        "share": 3.5 / 6,
        "attains": 4 / 6,
        "alone": 3 / 6,
    }


def test_under_historically_each_clause_contributes_its_own_window_minimum():
    trace = {"a": np.array([5.0, 1, 6, 7, 8, 2]), "b": np.array([3.0, 4, 4, 4, 9, 9])}
    # H[0, 0.1] a: 5 1 1 6 7 2   H[0, 0.1] b: 3 3 4 4 4 9   -> b a a b b a (rho 3 1 1 4 4 2)
    spec = "historically[0, 0.1](a > 0 and b > 0)"
    values = monitor.clause_robustness(spec, trace, 0.1)
    assert values["(a > 0.0)"].tolist() == [5, 1, 1, 6, 7, 2]
    assert values["(b > 0.0)"].tolist() == [3, 3, 4, 4, 4, 9]
    assert monitor.clause_shares(spec, trace, 0.1) == {"(a > 0.0)": 0.5, "(b > 0.0)": 0.5}
    assert monitor.evaluate(spec, trace, 0.1).tolist() == [3, 1, 1, 4, 4, 2]


def test_rho_is_exactly_the_min_of_the_clause_contributions_on_random_conjunctions():
    rng = random.Random(21)
    checked = 0
    while checked < 200:
        clauses = [random_formula(rng, rng.randint(0, 3), scales=True) for _ in range(rng.randint(2, 4))]
        body = clauses[0]
        for clause in clauses[1:]:
            body = s.And(body, clause) if rng.random() < 0.5 else s.And(clause, body)
        for _ in range(rng.randint(0, 2)):
            body = s.Historically(body, s.Interval(float(rng.randint(0, 2)), float(rng.randint(2, 5))))
        formula, trace = Formula(body), random_trace(rng, rng.randint(1, 30))
        try:
            rho = monitor.evaluate(formula, trace, 1.0)
        except monitor.SignalError:
            continue
        values = monitor.clause_robustness(formula, trace, 1.0)
        assert np.array_equal(np.min(np.vstack(list(values.values())), axis=0), rho), str(formula)
        result = monitor.clause_attribution(formula, trace, 1.0)
        assert abs(sum(result.share) - 1.0) < 1e-12
        bounds = zip(result.alone, result.share, result.attains, strict=True)
        assert all(alone <= share <= attains for alone, share, attains in bounds)
        checked += 1


def test_clauses_are_named_as_written_with_derived_signals():
    trace = {"v": np.array([10.0, 12.0, 0.0]), "d_f": np.array([30.0, 14.0, 2.0]), "x": np.array([0.5, 0.5, 0.5])}
    derived = [monitor.expression_signal("d_f_safe = 1.0*v")]
    shares = monitor.clause_shares("scale[10](d_f > d_f_safe) and scale[0.85](x < 0.85)", trace, 0.1, derived)
    # scaled margins: gap 2.0, 0.2, 0.2; lane 0.41, 0.41, 0.41 -> lane, gap, gap
    assert shares == {"scale[10.0](d_f > d_f_safe)": 2 / 3, "scale[0.85](x < 0.85)": 1 / 3}


def test_an_empty_trace_has_no_shares():
    result = monitor.clause_attribution("a > 0 and b > 0", {"a": np.zeros(0), "b": np.zeros(0)}, 0.1)
    assert result.samples == 0 and result.share == (0.0, 0.0) and result.tied == 0.0


def test_warnings_count_the_samples_before_each_onset_that_point_at_the_violated_clause():
    # a falls to -1 at sample 6 (b stays 1); before it, a determines rho on samples 4, 5 (a < b)
    # and b on 2, 3 (b < a): with a 4-sample window, 2 of 4 warning samples point at a.
    # Then both recover and b alone is violated at 10, with a tie a == b at sample 9.
    a = np.array([5, 5, 5, 5, 0.5, 0.5, -1, 3, 3, 2, 4, 4])
    b = np.array([1, 1, 1, 1, 1.0, 1.0, 1, 3, 3, 2, -1, 3])
    warnings = monitor.violation_warnings("a > 0 and b > 0", {"a": a, "b": b}, 1.0, lead_time=4.0)
    # onset 6: window 2..5 -> b, b, a, a -> 2 right; onset 10: window 7..9 (6 is violated) ->
    # ties a=b at 7, 8 and 9 -> 1/2 each
    assert (warnings.onsets, warnings.samples) == (2, 7)
    assert warnings.right == 2 + 1.5 and warnings.fraction == 3.5 / 7


def test_warnings_add_up_over_traces_and_skip_a_trace_that_starts_violated():
    trace = {"a": np.array([-1.0, 1.0, -1.0]), "b": np.array([2.0, 2.0, 2.0])}
    first = monitor.violation_warnings("a > 0 and b > 0", trace, 1.0, lead_time=1.0)
    assert (first.onsets, first.samples, first.right) == (1, 1, 1.0)  # the onset at 0 counts none
    total = first + first
    assert (total.onsets, total.samples, total.fraction) == (2, 2, 1.0)
    quiet = monitor.violation_warnings("a > 0 and b > 0", {"a": np.ones(3), "b": np.ones(3)}, 1.0)
    assert quiet.onsets == 0 and np.isnan(quiet.fraction)
    with pytest.raises(ValueError, match="2 s and 1 s windows"):
        _ = quiet + first


# --- the command line ---------------------------------------------------------------------


def _trace(tmp_path):
    t = (np.arange(6) * 0.1).tolist()
    rows = zip(t, [3.0, 1, 2, 0, 5, 1], [1.0, 2, 2, 4, 0, 3], strict=True)
    path = tmp_path / "trajectory.csv"
    path.write_text("time,a,b\n" + "".join(f"{r[0]!r},{r[1]!r},{r[2]!r}\n" for r in rows))
    return path


def test_spec_eval_clauses_prints_a_table_and_writes_json(tmp_path, capsys):
    path, out = _trace(tmp_path), tmp_path / "out" / "clauses.json"
    assert main(["spec", "eval", "a > 0 and b > 0", str(path), "--clauses", "--clauses-out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "clauses:    which top-level clause determines rho (is its minimum), over 6 samples" in text
    assert "    share  attains    alone  clause\n" in text
    assert "   58.3 %   66.7 %   50.0 %  (a > 0.0)\n" in text
    assert "   41.7 %   50.0 %   33.3 %  (b > 0.0)\n" in text
    assert "  ties on 16.7 % of samples (a sample where k clauses" in text
    record = json.loads(out.read_text())
    expected = monitor.clause_attribution("a > 0 and b > 0", load_trace(path), 0.1).to_dict()
    assert {k: record[k] for k in expected} == expected
    assert record["trace"] == str(path) and record["dt"] == 0.1 and record["limits"] is None
    assert "  before violations: no violation onset\n" in text
    assert record["before_violations"] == {"lead_time": 2.0, "onsets": 0, "samples": 0, "right": None}
    # a < 0.5 from sample 3: samples 1 (a alone) and 2 (a tied with b) warned of it
    assert main(["spec", "eval", "a > 0.5 and b > 0.5", str(path), "--clauses", "--lead-time", "0.2"]) == 0
    assert "rho came from the clause then violated on 75.0 % of the 2 samples in the 0.2 s before the 1" in (
        capsys.readouterr().out
    )
    # --clauses-out alone implies --clauses
    assert main(["spec", "eval", "a > 0 and b > 0", str(path), "--clauses-out", str(out)]) == 0
    assert "ties on 16.7 %" in capsys.readouterr().out


def test_spec_eval_clauses_refuses_other_shapes_before_any_output(tmp_path, capsys):
    assert main(["spec", "eval", "a > 0 or b > 0", str(_trace(tmp_path)), "--clauses"]) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "clause attribution needs a conjunction" in captured.err and "\n  ^^^^^^^^^^^^^^\n" in captured.err
    assert main(["spec", "eval", "a > 0 or b > 0", str(_trace(tmp_path))]) == 0  # without --clauses: fine


# --- the named specs on IDM traces ----------------------------------------------------------


def test_the_default_is_the_unscaled_formula_with_scales():
    assert SPECS["default"] == DEFAULT_SPEC and SPECS["unscaled"] == UNSCALED_SPEC
    unscaled, default = monitor.parse(UNSCALED_SPEC), monitor.parse(DEFAULT_SPEC)
    stripped = str(default).replace("scale[15.0]", "").replace("scale[0.85]", "")
    assert monitor.parse(stripped) == unscaled


@pytest.fixture(scope="module")
def idm_trace(tmp_path_factory) -> tuple:
    """An IDM episode of the default scenario (seed 0), as pomsrl simulate writes it."""
    run = tmp_path_factory.mktemp("idm") / "run"
    assert main(["simulate", "--seed", "0", "--out", str(run), "--step-timeout", "0"]) == 0
    return load_trace(run / "trajectory.csv"), safe_distance_signals(SafeDistanceParams.uniform(8.0))


def test_on_an_idm_trace_the_lane_clause_decides_unscaled_and_the_gaps_decide_the_default(idm_trace):
    trace, derived = idm_trace
    unscaled = monitor.clause_attribution(UNSCALED_SPEC, trace, 0.1, derived)
    assert unscaled.attains == (0.0, 0.0, 1.0, 1.0)  # the two lane atoms, tied at lat_offset = 0
    default = monitor.clause_attribution(DEFAULT_SPEC, trace, 0.1, derived)
    gaps = default.share[0] + default.share[1]
    assert gaps > 0.5 and default.share[0] > 0.1 and default.share[1] > 0.1
    # the same verdicts: scales preserve every margin's sign
    rho_unscaled, rho = (monitor.evaluate(spec, trace, 0.1, derived) for spec in (UNSCALED_SPEC, DEFAULT_SPEC))
    assert np.array_equal(np.sign(rho), np.sign(rho_unscaled))


def test_pooled_attributions_weigh_each_trace_by_its_samples():
    short = {"a": np.array([1.0, 3.0]), "b": np.array([2.0, 2.0])}  # a, then b: shares 1/2, 1/2
    long = {"a": np.array([5.0, 5.0, 5.0, 5.0]), "b": np.array([1.0, 1.0, 1.0, 1.0])}  # b alone: 0, 1
    pooled = monitor.pooled([monitor.clause_attribution("a > 0 and b > 0", t, 0.1) for t in (short, long)])
    assert pooled.samples == 6 and pooled.tied == 0.0
    np.testing.assert_allclose(pooled.share, (1 / 6, 5 / 6), rtol=1e-15)
    with pytest.raises(ValueError, match="same spec"):
        monitor.pooled(
            [
                monitor.clause_attribution("a > 0 and b > 0", short, 0.1),
                monitor.clause_attribution("b > 0 and a > 0", short, 0.1),
            ]
        )
