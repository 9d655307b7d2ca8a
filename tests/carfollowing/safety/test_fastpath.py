"""The compiled fast path equals CasADi's evaluation and honours the derived-signal contract."""

import math

import numpy as np
import pytest

from pomsrl.carfollowing.safety import SafeDistanceError, SafeDistanceParams, safe_distance_signals, signal_function
from pomsrl.monitor.derived import DerivedSignal
from pomsrl.monitor.safety.codegen import CompiledFunction

PARAMS = SafeDistanceParams.uniform(
    8.0,
    t_react=0.75,
    a_react=1.0,
    b_ego_min=8.0,
    b_ego_max=8.0,
    b_front_max=4.0,
    b_rear_min=9.5,
    eps_v=0.5,
    eps_d=0.25,
)


@pytest.fixture(scope="module")
def signals():
    return {s.name: s for s in safe_distance_signals(PARAMS)}


def test_contract(signals):
    assert all(isinstance(s, DerivedSignal) for s in signals.values())
    assert signals["d_f_safe"].inputs == ("v", "v_f")
    assert signals["d_b_safe"].inputs == ("v_b", "v")


@pytest.mark.parametrize("name", ["d_f_safe", "d_b_safe"])
def test_equals_casadi_on_a_grid(signals, name):
    reference = signal_function(PARAMS, name)
    speeds = np.linspace(0, 45, 61)
    a, b = (x.ravel() for x in np.meshgrid(speeds, speeds))
    expected = np.asarray(reference.map(a.size)(a[None], b[None])).ravel()
    function = signals[name].function
    np.testing.assert_allclose(function(a, b), expected, rtol=1e-13, atol=1e-13)
    for x, y, e in zip(a[::97], b[::97], expected[::97]):
        got = function(float(x), float(y))
        assert type(got) is float
        assert got == pytest.approx(e, rel=1e-13, abs=1e-13)


def test_broadcasting_and_scalar_kinds(signals):
    f = signals["d_f_safe"].function
    out = f(np.array([[10.0], [20.0]]), np.array([5.0, 10.0, 15.0]))
    assert out.shape == (2, 3)
    assert out[1, 1] == f(20.0, 10.0)
    assert f(np.float64(20.0), 10) == f(20.0, 10.0)
    zero_d = f(np.array(20.0), 10.0)
    assert isinstance(zero_d, np.ndarray) and zero_d.shape == () and float(zero_d) == f(20.0, 10.0)
    assert f([20.0], [10.0]).shape == (1,)


def test_nan_in_nan_out(signals):
    f = signals["d_f_safe"].function
    assert math.isnan(f(math.nan, 10.0))
    out = f(np.array([20.0, math.nan]), 10.0)
    assert not math.isnan(out[0]) and math.isnan(out[1])


def test_bad_inputs_are_clear(signals):
    f = signals["d_f_safe"].function
    with pytest.raises(TypeError, match="d_f_safe takes 2 arguments"):
        f(1.0)
    with pytest.raises(SafeDistanceError, match="d_f_safe takes numbers or numeric arrays"):
        f("fast", 1.0)
    with pytest.raises(SafeDistanceError, match="broadcast"):
        f(np.zeros(3), np.zeros(4))


def test_builds_once_into_the_cache(tmp_path):
    reference = signal_function(SafeDistanceParams.uniform(8.0, t_react=0.9), "d_f_safe")
    first = CompiledFunction(reference, tmp_path)
    assert first.built and first.path.parent == tmp_path and first.path.exists()
    assert (tmp_path / (first.path.name.split(".")[0] + ".c")).exists()
    again = CompiledFunction(reference, tmp_path)
    assert not again.built and again.path == first.path
    assert again(20.0, 10.0) == first(20.0, 10.0) == pytest.approx(float(reference(20.0, 10.0)), rel=1e-14)


def test_missing_compiler_is_explained(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "no-such-compiler-here")
    reference = signal_function(SafeDistanceParams.uniform(8.0, t_react=0.123), "d_b_safe")
    with pytest.raises(SafeDistanceError, match="no C compiler 'no-such-compiler-here'"):
        CompiledFunction(reference, tmp_path / "fresh")
