"""Robustness semantics against independent oracles.

- the brute-force reference (pstl_reference.py, written from DESIGN.md's definitions),
- rtamt's discrete-time online monitor (its past-time operators are exact),
- properties: online == offline, sign vs Boolean semantics, negation and duality symmetry,
  monotonicity under signal shifts,
- hand-computed sequences.
All comparisons are exact (``np.array_equal``): the monitors select and combine the same
floats, so there is no tolerance to hide behind.
"""

from __future__ import annotations

import logging
import random

import numpy as np
import pytest
from pstl_random import SIGNALS, random_formula, random_trace, rtamt_representable, rtamt_robustness, to_rtamt
from pstl_reference import robustness, satisfied

from pomsrl import monitor
from pomsrl.monitor import syntax as s
from pomsrl.monitor.formula import Formula

INF = np.inf


def _online(formula, trace, dt=1.0):
    m = monitor.OnlineMonitor(formula, dt)
    n = len(next(iter(trace.values())))
    return np.array([m.update({k: v[i] for k, v in trace.items()}) for i in range(n)])


def _cases(seed: int, count: int, **kwargs):
    rng = random.Random(seed)
    made = 0
    while made < count:
        root = random_formula(rng, rng.randint(1, 4), **kwargs)
        trace = random_trace(rng, rng.randint(1, 25))
        try:
            offline = monitor.evaluate(Formula(root), trace, 1.0)
        except monitor.SignalError:  # inf - inf in an atom: refused by policy, tested elsewhere
            continue
        made += 1
        yield root, trace, offline


def test_online_offline_and_reference_agree_exactly():
    for root, trace, offline in _cases(seed=1, count=400):
        reference = np.array(robustness(root, trace))
        assert np.array_equal(offline, reference), str(Formula(root))
        assert np.array_equal(_online(Formula(root), trace), offline), str(Formula(root))


def test_against_rtamt():
    pytest.importorskip("rtamt")
    logging.getLogger().setLevel(logging.ERROR)  # rtamt warns about every implicit declaration
    compared = 0
    for root, trace, offline in _cases(seed=2, count=150):
        if not rtamt_representable(root):
            continue
        theirs = rtamt_robustness(root, trace)
        assert np.array_equal(theirs, offline), (to_rtamt(root), theirs, offline)
        compared += 1
    assert compared > 100


def test_sign_agrees_with_boolean_semantics():
    checked = 0
    for root, trace, offline in _cases(seed=3, count=300):
        for t, rho in enumerate(offline):
            if rho != 0:
                assert satisfied(root, trace, 1.0, t) == (rho > 0), (str(Formula(root)), t)
                checked += 1
    assert checked > 1000


def test_negation_and_duality_are_exact():
    for root, trace, offline in _cases(seed=4, count=150):
        assert np.array_equal(monitor.evaluate(Formula(s.Not(root)), trace, 1.0), -offline)
        interval = s.Interval(1.0, 4.0)
        once = monitor.evaluate(Formula(s.Once(s.Not(root), interval)), trace, 1.0)
        hist = monitor.evaluate(Formula(s.Historically(root, interval)), trace, 1.0)
        assert np.array_equal(hist, -once)


def test_monotone_under_signal_shifts():
    rng = random.Random(5)
    for root, trace, offline in _cases(seed=5, count=150, negation=False, arithmetic=False):
        shift = rng.uniform(0.01, 2.0)
        raised = {k: v + shift for k, v in trace.items()}
        assert np.all(monitor.evaluate(Formula(root), raised, 1.0) >= offline)


@pytest.mark.parametrize(
    "spec, a, b, expected",
    [
        # once[0,2]: max over the last three samples; historically[1,2]: empty for t < 1
        ("once[0, 0.2](a > 0)", [1, -2, -3, -4, 5], None, [1, 1, 1, -2, 5]),
        ("historically[0.1, 0.2](a > 0)", [1, -2, 3, 4, 5], None, [INF, 1, -2, -2, 3]),
        ("prev (a > 0)", [1, 2, 3], None, [-INF, 1, 2]),
        # a since b: b held at t' and a ever since: max_t' min(b(t'), a on (t', t])
        ("(a > 0) since (b > 0)", [5, 4, 3, -1, 2], [1, -9, -9, -9, -9], [1, 1, 1, -1, -1]),
        ("(a > 0) since[0.1, 0.2] (b > 0)", [5, 4, 3, 2, 1], [7, -9, -9, -9, -9], [-INF, 4, 3, -9, -9]),
        # not binds tighter than ->: max(-(-a), 1 - b)
        ("not (a > 0) -> (b < 1)", [2, -2], [0, 3], [2, -2]),
    ],
)
def test_hand_computed_sequences(spec, a, b, expected):
    trace = {"a": np.array(a, float)}
    if b is not None:
        trace["b"] = np.array(b, float)
    assert monitor.evaluate(spec, trace, 0.1).tolist() == expected
    assert _online(spec, trace, 0.1).tolist() == expected


def test_long_windows_online_equals_offline_and_reference():
    rng = np.random.default_rng(0)
    n = 300
    trace = {"a": rng.normal(size=n), "b": rng.normal(size=n)}
    spec = "historically[0, 2]((a > 0) or once[0.5, 12](b > 1)) and ((a > -1) since[0.3, 4] (b > 0))"
    offline = monitor.evaluate(spec, trace, 0.1)
    assert np.array_equal(_online(spec, trace, 0.1), offline)
    assert np.array_equal(np.array(robustness(monitor.parse(spec).root, trace, 0.1)), offline)


def test_window_of_ten_thousand_steps():
    rng = np.random.default_rng(1)
    n = 25_000
    trace = {"a": rng.normal(size=n), "b": rng.normal(size=n)}
    spec = "historically[0, 1000]((a > -3.5) and once[0, 1000](b > 3))"
    offline = monitor.evaluate(spec, trace, 0.1)
    assert np.array_equal(_online(spec, trace, 0.1), offline)
    # independent check of the window by numpy striding
    b = np.concatenate([np.full(10_000, -np.inf), trace["b"] - 3])
    once = np.lib.stride_tricks.sliding_window_view(b, 10_001).max(axis=1)
    inner = np.concatenate([np.full(10_000, np.inf), np.minimum(trace["a"] + 3.5, once)])
    assert np.array_equal(np.lib.stride_tricks.sliding_window_view(inner, 10_001).min(axis=1), offline)


def test_batched_monitors_equal_offline_on_random_formulas():
    rng = random.Random(6)
    for root, _, _ in _cases(seed=6, count=60):
        traces = [random_trace(rng, 20) for _ in range(5)]
        try:
            expected = [monitor.evaluate(Formula(root), trace, 1.0) for trace in traces]
        except monitor.SignalError:
            continue
        batch = monitor.BatchMonitor(Formula(root), 1.0, len(traces))
        rows = [batch.update({k: np.array([tr[k][t] for tr in traces]) for k in SIGNALS}) for t in range(20)]
        assert np.array_equal(np.array(rows).T, np.array(expected)), str(Formula(root))
