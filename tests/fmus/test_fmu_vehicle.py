"""The ego Vehicle FMU against closed-form kinematics (constant inputs are integrated exactly)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

OUT = ("x", "y", "psi", "v", "a")
TAU = 0.2


def lag_motion(a0: float, v0: float, u: float, tau: float, t: np.ndarray) -> tuple[np.ndarray, ...]:
    """Acceleration, speed and distance of a' = (u - a)/tau, v' = a (hand-integrated)."""
    decay = np.exp(-t / tau)
    a = u + (a0 - u) * decay
    v = v0 + u * t + (a0 - u) * tau * (1 - decay)
    s = v0 * t + u * t**2 / 2 + (a0 - u) * tau * (t - tau * (1 - decay))
    return a, v, s


def bisect_root(f, lo: float, hi: float) -> float:
    """Plain bisection, independent of the FMU's Newton iteration."""
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("dt, max_substep", [(0.1, 0.01), (0.03, 0.01), (0.7, 0.05), (0.25, 1.0)])
def test_braking_without_lag_matches_closed_form(open_fmu, dt, max_substep):
    ego = open_fmu("Vehicle")
    ego.initialize(x0=10.0, v0=20.0, tau_a=0.0, max_substep=max_substep, a_cmd=-8.0)
    n = int(round(4.0 / dt))
    run = ego.run(dt, n, OUT)
    t = run[:, 0]
    t_stop = 20.0 / 8.0
    tt = np.minimum(t, t_stop)
    np.testing.assert_allclose(run[:, 1], 10.0 + 20.0 * tt - 4.0 * tt**2, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run[:, 4], np.maximum(0.0, 20.0 - 8.0 * t), rtol=0, atol=1e-9)
    stopped = t > t_stop + 1e-9  # t accumulates rounding: 25 * 0.1 is 2.5000000000000004
    assert run[stopped, 1] == pytest.approx(np.full(stopped.sum(), 10.0 + 25.0), abs=1e-9)  # v0^2 / (2 a_max)
    assert np.all(run[stopped, 5] == 0.0)  # stopped: a = 0 although the command still brakes
    assert np.all(np.diff(run[:, 1]) >= 0.0), "the car must never reverse"


@pytest.mark.parametrize("dt", [0.1, 0.07, 0.5])
def test_braking_with_lag_matches_closed_form(open_fmu, dt):
    ego = open_fmu("Vehicle")
    ego.initialize(v0=20.0, tau_a=TAU, a_cmd=-8.0)
    run = ego.run(dt, int(round(5.0 / dt)), OUT)
    t = run[:, 0]
    t_stop = bisect_root(lambda s: lag_motion(0.0, 20.0, -8.0, TAU, np.array(s))[1], 0.0, 5.0)
    a, v, s = lag_motion(0.0, 20.0, -8.0, TAU, np.minimum(t, t_stop))
    moving = t < t_stop
    np.testing.assert_allclose(run[:, 1], s, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run[moving, 4], v[moving], rtol=0, atol=1e-9)
    np.testing.assert_allclose(run[moving, 5], a[moving], rtol=0, atol=1e-9)
    assert np.all(run[~moving, 4] == 0.0) and np.all(run[~moving, 5] == 0.0)
    # the lag adds about v0*tau - a_max*tau^2/2 to the stopping distance of 25 m
    assert run[-1, 1] == pytest.approx(25.0 + 20.0 * TAU - 8.0 * TAU**2 / 2, abs=1e-3)


def test_restart_after_stop_waits_for_the_lagged_acceleration(open_fmu):
    ego = open_fmu("Vehicle")
    ego.initialize(v0=5.0, tau_a=TAU, a_cmd=-8.0)
    dt = 0.1
    ego.run(dt, 20, OUT)  # stops after ~0.8 s, then stands
    t_switch = ego.time
    x_stop = ego.get("x")[0]
    a_switch = -8.0 * (1 - math.exp(-t_switch / TAU))  # the lag state keeps following the command
    run = ego.run(dt, 10, OUT, a_cmd=2.0)
    t_go = TAU * math.log((2.0 - a_switch) / 2.0)  # lagged acceleration crosses 0
    since = np.maximum(run[:, 0] - t_switch - t_go, 0.0)
    _, v, s = lag_motion(0.0, 0.0, 2.0, TAU, since)
    np.testing.assert_allclose(run[:, 4], v, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run[:, 1], x_stop + s, rtol=0, atol=1e-9)


def test_commands_are_clipped_to_the_limits(open_fmu):
    ego = open_fmu("Vehicle")
    ego.initialize(v0=10.0, tau_a=0.0, a_cmd=50.0, steer_cmd=-3.0)
    run = ego.run(0.1, 10, OUT)
    assert run[1:, 5] == pytest.approx(3.0)  # a_accel_max
    np.testing.assert_allclose(run[:, 4], 10.0 + 3.0 * run[:, 0], atol=1e-9)
    yaw_rate = np.diff(run[:, 3]) / 0.1
    speed_mid = 10.0 + 3.0 * (run[:-1, 0] + 0.05)
    np.testing.assert_allclose(yaw_rate, speed_mid * math.tan(-0.5) / 2.7, rtol=1e-9)


@pytest.mark.parametrize("steer", [0.1, -0.3])
def test_constant_steering_drives_the_bicycle_circle(open_fmu, steer):
    ego = open_fmu("Vehicle")
    v0, wheelbase, d = 15.0, 2.7, 4.5 - 0.9  # front bumper ahead of the rear axle by length - rear_overhang
    ego.initialize(x0=d, y0=0.0, v0=v0, steer_cmd=steer)
    run = ego.run(0.1, 40, OUT)
    t, x, y, psi = run[:, 0], run[:, 1], run[:, 2], run[:, 3]
    radius = wheelbase / math.tan(steer)
    np.testing.assert_allclose(psi, v0 * t / radius, rtol=0, atol=1e-9)  # yaw rate v tan(delta) / L
    x_ra, y_ra = x - d * np.cos(psi), y - d * np.sin(psi)
    np.testing.assert_allclose(x_ra, radius * np.sin(psi), rtol=0, atol=1e-9)
    np.testing.assert_allclose(y_ra, radius * (1 - np.cos(psi)), rtol=0, atol=1e-9)
    np.testing.assert_allclose(run[:, 4], v0, atol=1e-12)


def test_lateral_offset_follows_the_tunable_lane_centre(open_fmu):
    ego = open_fmu("Vehicle")
    ego.initialize(y0=1.0, lane_center_y=0.25)
    assert ego.get("lat_offset") == pytest.approx([0.75])
    ego.set(lane_center_y=-0.5)  # tunable: allowed in step mode
    ego.step(0.1)
    assert ego.get("lat_offset") == pytest.approx([1.5])


def test_fmi2_and_fmi3_builds_give_identical_results(open_fmu):
    runs = []
    for version in (2, 3):
        ego = open_fmu("Vehicle", fmi_version=version)
        ego.initialize(v0=12.0, psi0=0.05, x0=3.0, y0=-1.0)
        parts = [
            ego.run(0.1, 15, OUT, a_cmd=1.5, steer_cmd=0.2),
            ego.run(0.05, 40, OUT, a_cmd=-8.0, steer_cmd=-0.1),
            ego.run(0.2, 10, OUT, a_cmd=2.0, steer_cmd=0.0),
        ]
        runs.append(np.vstack(parts))
    assert np.array_equal(runs[0], runs[1])
    assert np.all(runs[0][:, 4] >= 0.0)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    commands=st.lists(st.tuples(st.floats(-12.0, 5.0), st.floats(-0.7, 0.7)), min_size=1, max_size=12),
    v0=st.floats(0.0, 30.0),
    tau=st.sampled_from([0.0, 0.05, 0.3]),
    max_substep=st.sampled_from([0.01, 0.07, 1.0]),
)
def test_result_does_not_depend_on_the_step_size(open_fmu, commands, v0, tau, max_substep):
    """Exact integration: holding each command for one 0.4 s step or four 0.1 s steps is the same,
    including stops and restarts inside steps; and the car never reverses."""
    coarse, fine = open_fmu("Vehicle"), open_fmu("Vehicle")
    for fmu in (coarse, fine):
        fmu.reset()
        fmu.initialize(v0=v0, tau_a=tau, max_substep=max_substep)
    for a_cmd, steer in commands:
        coarse_rows = coarse.run(0.4, 1, OUT, a_cmd=a_cmd, steer_cmd=steer)
        fine_rows = fine.run(0.1, 4, OUT, a_cmd=a_cmd, steer_cmd=steer)
        np.testing.assert_allclose(fine_rows[-1, 1:], coarse_rows[-1, 1:], rtol=1e-12, atol=1e-9)
        assert np.all(fine_rows[:, 4] >= 0.0)
        # psi' = v tan(delta) / L: driving backwards would turn the heading against the steering
        assert np.all(np.diff(fine_rows[:, 3]) * steer >= 0.0)
