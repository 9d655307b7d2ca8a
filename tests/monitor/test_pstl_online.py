"""Online and batched monitors: API, reset, NaN/missing policy, derived signals, bounded state."""

from __future__ import annotations

import gc
import math
import weakref

import numpy as np
import pytest

from pomsrl import monitor
from pomsrl.monitor.derived import DerivedSignal

SPEC = "historically[0, 0.5]((a > 0) and once[0, 0.3](b > 0))"


def _trace(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {"a": rng.normal(size=n) + 0.5, "b": rng.normal(size=n)}


def test_update_reset_verdict_and_subformulas():
    trace = _trace(50)
    expected = monitor.evaluate(SPEC, trace, 0.1)
    m = monitor.OnlineMonitor(SPEC, 0.1)
    assert math.isnan(m.robustness)
    for _ in range(2):  # reset gives the same run again
        values = [m.update({"a": trace["a"][i], "b": trace["b"][i]}) for i in range(50)]
        assert values == expected.tolist()
        assert m.step == 50 and m.verdict == (expected[-1] >= 0)
        parts = m.subformulas()
        assert parts["(a > 0.0)"] == trace["a"][-1]
        assert parts[str(m.formula)] == expected[-1]
        m.reset()
    assert m.step == 0


def test_batch_equals_independent_monitors_and_resets_per_index():
    n, steps = 8, 40
    traces = [_trace(steps, seed) for seed in range(n)]
    batch = monitor.BatchMonitor(SPEC, 0.1, n)
    singles = [monitor.OnlineMonitor(SPEC, 0.1) for _ in range(n)]
    for t in range(steps):
        if t == 17:  # environments 2 and 5 start a new episode
            batch.reset([2, 5])
            singles[2].reset()
            singles[5].reset()
        columns = {k: np.array([tr[k][t] for tr in traces]) for k in ("a", "b")}
        if t % 2:
            out = batch.update(columns)
        else:
            out = batch.update_array(np.column_stack([columns[k] for k in batch.signals]))
        single = [m.update({k: tr[k][t] for k in ("a", "b")}) for m, tr in zip(singles, traces)]
        assert out.tolist() == single
    assert batch.verdict.tolist() == [v >= 0 for v in single]
    parts = batch.subformulas()
    assert parts[str(batch.formula)].tolist() == single


def test_nan_is_refused_and_leaves_the_state_untouched():
    m = monitor.OnlineMonitor(SPEC, 0.1)
    reference = monitor.OnlineMonitor(SPEC, 0.1)
    m.update({"a": 1.0, "b": 1.0})
    reference.update({"a": 1.0, "b": 1.0})
    with pytest.raises(monitor.SignalError, match=r"signal 'b' is NaN at step 1"):
        m.update({"a": 1.0, "b": math.nan})
    assert m.step == 1
    assert m.update({"a": -2.0, "b": 3.0}) == reference.update({"a": -2.0, "b": 3.0})
    inf = monitor.OnlineMonitor("a - b > 0", 0.1)
    with pytest.raises(monitor.SignalError, match=r"atom \(\(a - b\) > 0.0\) evaluates to NaN"):
        inf.update({"a": math.inf, "b": math.inf})
    batch = monitor.BatchMonitor(SPEC, 0.1, 3)
    with pytest.raises(monitor.SignalError, match="monitor 2, step 0"):
        batch.update({"a": np.array([1.0, 2.0, math.nan]), "b": np.zeros(3)})
    with pytest.raises(monitor.SignalError, match="'b' is NaN at sample 3"):
        monitor.evaluate(SPEC, {"a": np.ones(5), "b": np.array([1, 2, 3, math.nan, 5.0])}, 0.1)


def test_missing_and_malformed_signals():
    m = monitor.OnlineMonitor(SPEC, 0.1)
    with pytest.raises(monitor.SignalError, match=r"lacks signal\(s\) 'b'; the spec needs a, b"):
        m.update({"a": 1.0})
    with pytest.raises(monitor.SignalError, match="signal .a. must be a number, got .fast."):
        m.update({"a": "fast", "b": 1.0})
    with pytest.raises(monitor.SignalError, match="different lengths"):
        monitor.evaluate(SPEC, {"a": np.ones(3), "b": np.ones(4)}, 0.1)
    with pytest.raises(monitor.SignalError, match="lacks signal"):
        monitor.evaluate(SPEC, {"a": np.ones(3)}, 0.1)
    with pytest.raises(monitor.SpecError, match="not a multiple of dt = 0.2"):
        monitor.OnlineMonitor(SPEC, 0.2)


def test_expression_and_function_derived_signals_agree():
    spec = "historically[0, 1](d_f > d_f_safe)"
    text = monitor.expression_signal("d_f_safe = 1.0*v + v^2/16", signals=["v"])
    python = text.as_derived()
    # an opaque function as the safety package would supply it (numpy broadcasting)
    opaque = DerivedSignal("d_f_safe", ("v",), lambda v: 1.0 * np.asarray(v) + np.asarray(v) * np.asarray(v) / 16.0)
    rng = np.random.default_rng(3)
    trace = {"d_f": rng.uniform(0, 60, 80), "v": rng.uniform(0, 30, 80)}
    by_hand = {"d_f": trace["d_f"], "d_f_safe": 1.0 * trace["v"] + trace["v"] * trace["v"] / 16}
    expected = monitor.evaluate(spec, by_hand, 0.1)
    for derived in (text, python, opaque):
        assert np.array_equal(monitor.evaluate(spec, trace, 0.1, derived=[derived]), expected)
        m = monitor.OnlineMonitor(spec, 0.1, derived=[derived])
        assert m.signals == ("d_f", "v")
        online = [m.update({"d_f": trace["d_f"][i], "v": trace["v"][i]}) for i in range(80)]
        assert online == expected.tolist()
        batch = monitor.BatchMonitor(spec, 0.1, 80, derived=[derived])
        # 80 monitors at their first sample: the window holds just that sample
        assert np.array_equal(batch.update(trace), trace["d_f"] - by_hand["d_f_safe"])


def test_derived_signal_chains_and_errors():
    base = monitor.expression_signal("s = 2 * v")
    chained = DerivedSignal("t", ("s",), lambda s: s + 1.0)
    m = monitor.OnlineMonitor("t > 5", 0.1, derived=[base, chained])
    assert m.signals == ("v",) and m.update({"v": 3.0}) == 2.0
    with pytest.raises(monitor.SpecError, match="cycle"):
        monitor.OnlineMonitor(
            "x > 0", 0.1, derived=[monitor.expression_signal("x = y + 1"), monitor.expression_signal("y = x")]
        )
    with pytest.raises(monitor.SpecError, match="defined twice"):
        monitor.OnlineMonitor("x > 0", 0.1, derived=[base, base])
    with pytest.raises(monitor.SpecError) as info:
        monitor.expression_signal("d = v ++ 1", signals=["v"])
    assert info.value.column == 8
    with pytest.raises(monitor.SpecError, match="unknown signal 'w'"):
        monitor.expression_signal("d = v + w", signals=["v"])


def test_state_is_bounded_by_the_windows():
    small = monitor.OnlineMonitor("historically[0, 1](once[0, 1](a > 0))", 0.1)
    large = monitor.OnlineMonitor("historically[0, 1000](once[0, 1000](a > 0))", 0.1)
    # 10 001 samples per window: values + indices, 16 bytes each (plus constant headers)
    assert large.program.dstate_init.size == 2 * 10_001
    assert small.program.dstate_init.size == 2 * 11
    assert large.program.istate_init.size == 2 * (3 + 10_001)


def test_a_dropped_monitor_is_freed_without_the_cycle_collector():
    # the monitor service drops megabytes of episode state under load: a reference cycle would
    # keep it until a full collection, which stalls every other run's step
    gc.disable()
    try:
        for build in (lambda: monitor.OnlineMonitor(SPEC, 0.1), lambda: monitor.BatchMonitor(SPEC, 0.1, 3)):
            built = build()
            gone, state = weakref.ref(built), weakref.ref(built._kernel)
            del built
            assert gone() is None and state() is None
    finally:
        gc.enable()


def test_update_kept_after_its_monitor_still_refuses_clearly():
    update = monitor.OnlineMonitor(SPEC, 0.1).update
    assert update({"a": 1.0, "b": 1.0}) == 1.0
    with pytest.raises(monitor.SignalError, match="'b' is NaN at step 1"):
        update({"a": 1.0, "b": math.nan})
    with pytest.raises(monitor.SignalError, match="lacks signal.*'b'"):
        update({"a": 1.0})


def test_constant_spec_and_bad_batch_size():
    assert monitor.evaluate("1 > 0", {"a": np.zeros(4)}, 0.1).tolist() == [1.0] * 4
    with pytest.raises(monitor.SignalError, match="n >= 1"):
        monitor.BatchMonitor(SPEC, 0.1, 0)


def test_errors_are_the_same_on_the_fast_and_the_derived_path():
    fast = monitor.OnlineMonitor("x > y", 0.1)
    slow = monitor.OnlineMonitor("x > y", 0.1, derived=[DerivedSignal("y", ("v",), lambda v: v)])
    for m, sample in ((fast, {"x": 1.0, "y": math.nan}), (slow, {"x": 1.0, "v": math.nan})):
        assert m.update({k: 0.5 for k in sample}) == 0.0
        with pytest.raises(monitor.SignalError, match="is NaN at step 1"):
            m.update(sample)
        with pytest.raises(monitor.SignalError, match="lacks signal"):
            m.update({"x": 1.0})
        assert m.step == 1 and m.robustness == 0.0
