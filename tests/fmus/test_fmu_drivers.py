"""FrontDriver, RearDriver (IDM) and Sensor FMUs against closed forms and their documented semantics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

XVA = ("x", "v", "a")
RANDOM = dict(profile=1, v0=20.0, v_min=10.0, v_max=25.0, t_change=3.0, a_comf=2.0)


def front_run(open_fmu, dt: float, seconds: float, **params) -> np.ndarray:
    front = open_fmu("FrontDriver")
    front.initialize(**params)
    return front.run(dt, int(round(seconds / dt)), XVA)


def test_front_same_seed_same_trajectory_other_seed_differs(open_fmu):
    a = front_run(open_fmu, 0.1, 30.0, seed=7, **RANDOM)
    b = front_run(open_fmu, 0.1, 30.0, seed=7, **RANDOM)
    c = front_run(open_fmu, 0.1, 30.0, seed=8, **RANDOM)
    assert np.array_equal(a, b)
    assert np.max(np.abs(a[:, 2] - c[:, 2])) > 0.5
    assert np.all((a[:, 2] >= 10.0 - 1e-12) & (a[:, 2] <= 25.0 + 1e-12))
    assert set(np.unique(a[:, 3])) <= {-2.0, 0.0, 2.0}  # +-a_comf or hold
    assert np.any(a[:, 3] != 0.0), "profile 1 must change speed"


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    seed=st.integers(-(2**31), 2**31 - 1),
    t_change=st.floats(0.3, 6.0),
    a_comf=st.floats(0.5, 4.0),
    t_brake=st.floats(-1.0, 20.0),
)
def test_front_profile_independent_of_step_size(open_fmu, seed, t_change, a_comf, t_brake):
    params = {**RANDOM, "profile": 2, "seed": seed, "t_change": t_change, "a_comf": a_comf, "t_brake": t_brake}
    coarse = front_run(open_fmu, 0.2, 24.0, **params)
    fine = front_run(open_fmu, 0.05, 24.0, **params)
    np.testing.assert_allclose(fine[::4, 1:3], coarse[:, 1:3], rtol=0, atol=1e-9)
    assert np.all(coarse[:, 2] >= 0.0)


def test_front_cruise_profile_is_constant_speed(open_fmu):
    run = front_run(open_fmu, 0.1, 10.0, profile=0, x0=40.0, v0=17.0)
    np.testing.assert_allclose(run[:, 1], 40.0 + 17.0 * run[:, 0], rtol=0, atol=1e-9)
    assert np.all(run[:, 2] == 17.0) and np.all(run[:, 3] == 0.0)


@pytest.mark.parametrize("dt", [0.1, 0.3])
def test_front_hard_brake_stops_at_closed_form_time_and_distance(open_fmu, dt):
    t_b, a_max = 7.2, 8.0
    run = front_run(open_fmu, dt, 12.0, seed=5, **{**RANDOM, "profile": 2}, t_brake=t_b, a_max=a_max)
    t, x, v = run[:, 0], run[:, 1], run[:, 2]
    k = int(np.argmin(np.abs(t - t_b)))  # a sample at the brake time (t_b is on both grids)
    assert t[k] == pytest.approx(t_b, abs=1e-9)
    x_b, v_b = x[k], v[k]
    assert v_b > 5.0
    t_stop = t_b + v_b / a_max
    after = t >= t_b
    tt = np.minimum(t[after], t_stop) - t_b
    np.testing.assert_allclose(v[after], np.maximum(0.0, v_b - a_max * (t[after] - t_b)), rtol=0, atol=1e-9)
    np.testing.assert_allclose(x[after], x_b + v_b * tt - a_max * tt**2 / 2, rtol=0, atol=1e-9)
    assert x[-1] == pytest.approx(x_b + v_b**2 / (2 * a_max), abs=1e-9)
    assert np.all(run[t > t_stop + 1e-9, 3] == 0.0)


def test_front_random_brake_time_is_seeded_and_in_range(open_fmu):
    def brake_time(seed: int) -> float:
        run = front_run(
            open_fmu,
            0.1,
            20.0,
            seed=seed,
            profile=2,
            t_brake=-1.0,
            t_brake_min=5.0,
            t_brake_max=15.0,
            v0=20.0,
            v_min=20.0,
            v_max=20.0,
        )
        return float(run[np.argmax(run[:, 3] == -8.0), 0])

    times = [brake_time(seed) for seed in range(6)]
    assert all(5.0 <= t <= 15.1 for t in times)
    assert len({round(t, 6) for t in times}) > 3
    assert brake_time(4) == times[4]


IDM = dict(v_desired=30.0, time_headway=1.5, min_gap=2.0, a_accel=1.5, b_comf=2.0, delta=4.0)


def idm_acceleration(v: float, gap: float, v_lead: float) -> float:
    """Treiber, Hennecke & Helbing (2000), written out independently of the C code."""
    s_star = IDM["min_gap"] + max(
        0.0, v * IDM["time_headway"] + v * (v - v_lead) / (2 * math.sqrt(IDM["a_accel"] * IDM["b_comf"]))
    )
    return IDM["a_accel"] * (1 - (v / IDM["v_desired"]) ** IDM["delta"] - (s_star / gap) ** 2)


def follow(open_fmu, gap0: float, v0: float, v_lead: float, seconds: float, dt: float = 0.1) -> np.ndarray:
    """Rear car behind a leader at constant speed; rows [t, gap, v, a]."""
    rear = open_fmu("RearDriver")
    x_lead0 = 100.0
    rear.initialize(x0=x_lead0 - 4.5 - gap0, v0=v0, x_lead=x_lead0, v_lead=v_lead, **IDM)
    rows = []
    for k in range(int(round(seconds / dt)) + 1):
        x_lead = x_lead0 + v_lead * k * dt
        x, v, a = rear.get(*XVA)
        rows.append([k * dt, x_lead - 4.5 - x, v, a])
        rear.set(x_lead=x_lead, v_lead=v_lead)
        rear.step(dt)
    return np.array(rows)


def equilibrium_gap(v: float) -> float:
    return (IDM["min_gap"] + v * IDM["time_headway"]) / math.sqrt(1 - (v / IDM["v_desired"]) ** IDM["delta"])


def test_idm_acceleration_matches_the_formula_at_initialisation(open_fmu):
    rear = open_fmu("RearDriver")
    rear.initialize(x0=0.0, v0=18.0, x_lead=30.0, v_lead=15.0, **IDM)
    assert rear.get("a")[0] == pytest.approx(idm_acceleration(18.0, 30.0 - 4.5, 15.0), rel=1e-12)


def test_idm_holds_the_equilibrium_gap(open_fmu):
    v = 20.0
    run = follow(open_fmu, equilibrium_gap(v), v, v, 20.0)
    np.testing.assert_allclose(run[:, 1], equilibrium_gap(v), rtol=0, atol=1e-9)
    np.testing.assert_allclose(run[:, 3], 0.0, atol=1e-9)


def test_idm_converges_to_the_equilibrium_gap(open_fmu):
    v = 15.0
    run = follow(open_fmu, equilibrium_gap(v) + 15.0, 10.0, v, 150.0)
    assert run[-1, 1] == pytest.approx(equilibrium_gap(v), abs=1e-3)
    assert run[-1, 2] == pytest.approx(v, abs=1e-4)


def test_idm_brakes_within_b_max_and_never_reverses(open_fmu):
    run = follow(open_fmu, 15.0, 25.0, 0.0, 10.0)  # closing fast on a standing leader
    assert np.all(run[:, 2] >= 0.0)
    assert np.all(run[:, 3] >= -8.0)
    assert run[-1, 2] == 0.0 and run[-1, 3] == 0.0


TRUE = dict(d_f_true=30.0, d_b_true=12.5, v_true=20.0, v_f_true=18.0, v_b_true=21.0)
MEASURED = ("d_f", "d_b", "v", "v_f", "v_b")


def sensor_run(open_fmu, steps: int, **params) -> tuple[np.ndarray, np.ndarray]:
    """Vary the true values each step; return (inputs set before each doStep, outputs after it)."""
    sensor = open_fmu("Sensor")
    sensor.initialize(**params, **TRUE)
    rng = np.random.default_rng(0)
    inputs, outputs = [], []
    for _ in range(steps):
        values = {k: v + rng.uniform(-5, 5) for k, v in TRUE.items()}
        sensor.set(**values)
        sensor.step(0.1)
        inputs.append(list(values.values()))
        outputs.append(sensor.get(*MEASURED))
    return np.array(inputs), np.array(outputs)


def test_sensor_with_zero_eps_passes_through_exactly(open_fmu):
    sensor = open_fmu("Sensor")
    sensor.initialize(**TRUE)
    assert sensor.get(*MEASURED) == list(TRUE.values())
    inputs, outputs = sensor_run(open_fmu, 50)
    assert np.array_equal(inputs, outputs)  # outputs at t_k+1 = inputs set before that doStep


def test_sensor_noise_is_bounded_uniform_and_seeded(open_fmu):
    eps = np.array([0.5, 0.5, 0.1, 0.1, 0.1])  # eps_d for the gaps, eps_v for the speeds
    inputs, outputs = sensor_run(open_fmu, 2000, eps_d=0.5, eps_v=0.1, seed=11)
    error = (outputs - inputs) / eps
    assert np.all(np.abs(error) <= 1.0 + 1e-9)
    assert np.all(error.max(axis=0) > 0.98) and np.all(error.min(axis=0) < -0.98)
    assert np.all(np.abs(error.mean(axis=0)) < 0.05)  # uniform on [-1, 1]: mean 0, sd 1/sqrt(3)
    assert np.all(np.abs(error.std(axis=0) - 1 / math.sqrt(3)) < 0.03)
    _, again = sensor_run(open_fmu, 2000, eps_d=0.5, eps_v=0.1, seed=11)
    _, other = sensor_run(open_fmu, 2000, eps_d=0.5, eps_v=0.1, seed=12)
    assert np.array_equal(outputs, again)
    assert not np.allclose(outputs, other)
