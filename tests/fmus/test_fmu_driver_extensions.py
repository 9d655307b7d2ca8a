"""The drivers' scenario-suite behaviours against closed forms: FrontDriver's lane entry
(``t_enter``/``in_lane``) and stop-and-go wave (profile 3), RearDriver's reaction time."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

XVA = ("x", "v", "a")
WAVE = dict(profile=3, x0=0.0, v0=12.0, v_low=2.0, v_high=14.0, a_wave=3.0, t_hold_min=1.0, t_hold_max=4.0)


@pytest.mark.parametrize("dt", [0.1, 0.25])
def test_front_in_lane_switches_at_the_first_point_at_or_after_t_enter(open_fmu, dt):
    front = open_fmu("FrontDriver")
    front.initialize(profile=0, x0=10.0, v0=11.0, t_enter=2.37)
    run = front.run(dt, int(round(5.0 / dt)), ("x", "in_lane"))
    t, x, in_lane = run[:, 0], run[:, 1], run[:, 2]
    np.testing.assert_array_equal(in_lane, (t >= 2.37).astype(float))
    np.testing.assert_allclose(x, 10.0 + 11.0 * t, rtol=0, atol=1e-9)  # the motion ignores the lane


def test_front_without_t_enter_is_always_in_lane(open_fmu):
    front = open_fmu("FrontDriver")
    front.initialize(profile=0, v0=11.0)
    assert set(front.run(0.1, 20, ("in_lane",))[:, 1]) == {1.0}


def wave_closed_form(t: np.ndarray, holds: list[float], p: dict) -> np.ndarray:
    """Speed of profile 3 for the given hold times: hold v0, ramp to v_low, hold, ramp to v_high, ..."""
    knots_t, knots_v = [0.0], [p["v0"]]
    level, target = p["v0"], p["v_low"]
    for hold in holds:
        knots_t.append(knots_t[-1] + hold)
        knots_v.append(level)
        knots_t.append(knots_t[-1] + abs(target - level) / p["a_wave"])
        knots_v.append(target)
        level, target = target, p["v_high"] if target == p["v_low"] else p["v_low"]
    return np.interp(t, knots_t, knots_v)


@pytest.mark.parametrize("dt", [0.05, 0.2])
def test_front_wave_is_piecewise_linear_between_the_levels(open_fmu, dt):
    run = open_fmu("FrontDriver")
    run.initialize(seed=11, **WAVE)
    rows = run.run(dt, int(round(40.0 / dt)), XVA)
    t, v, a = rows[:, 0], rows[:, 2], rows[:, 3]
    assert set(np.unique(a)) <= {-3.0, 0.0, 3.0}
    assert v.min() == pytest.approx(2.0, abs=1e-12) and v.max() == pytest.approx(14.0, abs=1e-12)
    # The holds are the times the car spends at constant speed between ramps: recover them from
    # the fine run and check the whole trajectory against the closed form they define.
    fine = open_fmu("FrontDriver")
    fine.initialize(seed=11, **WAVE)
    f = fine.run(0.001, 40_000, XVA)
    ramps = np.flatnonzero(np.diff(f[:, 3] != 0.0))  # indices where a switches
    starts, ends = f[ramps[0::2] + 1, 0], f[ramps[1::2] + 1, 0]
    holds = [starts[0] - 0.0] + list(starts[1:] - ends[: len(starts) - 1])
    assert all(1.0 - 2e-3 <= h <= 4.0 + 2e-3 for h in holds)
    np.testing.assert_allclose(v, wave_closed_form(t, holds + [4.0] * 5, WAVE), rtol=0, atol=3 * 3.0 * 1e-3)


def test_front_wave_is_independent_of_the_step_size(open_fmu):
    coarse, fine = open_fmu("FrontDriver"), open_fmu("FrontDriver")
    coarse.initialize(seed=5, **WAVE)
    fine.initialize(seed=5, **WAVE)
    c, f = coarse.run(0.2, 150, XVA), fine.run(0.05, 600, XVA)
    np.testing.assert_allclose(f[::4, 1:3], c[:, 1:3], rtol=0, atol=1e-9)


def rear_run(open_fmu, t_reaction: float, x_lead, v_lead, dt: float = 0.1, **params) -> np.ndarray:
    rear = open_fmu("RearDriver")
    rear.set(x_lead=x_lead(0.0), v_lead=v_lead(0.0))
    rear.initialize(t_reaction=t_reaction, **params)
    rows = [[0.0, *rear.get(*XVA)]]
    for _ in range(int(round(12.0 / dt))):
        rear.set(x_lead=x_lead(rear.time), v_lead=v_lead(rear.time))
        rear.step(dt)
        rows.append([rear.time, *rear.get(*XVA)])
    return np.array(rows)


def test_rear_reaction_time_delays_the_response_to_a_braking_leader(open_fmu):
    # The leader cruises at 15 m/s, then brakes at 4 m/s2 from t = 3 s; the follower starts in
    # equilibrium. The instant driver sees the brake at the point 3.1 s (the inputs are held over
    # a step) and brakes from then on; with 0.8 s it keeps its equilibrium acceleration (0) for
    # 0.8 s longer: it brakes from 3.9 s, so its first braking output is at 4.0 s.
    params = dict(x0=0.0, v0=15.0, v_desired=30.0, time_headway=1.5, min_gap=2.0, length_lead=4.5)
    s_e = (2.0 + 15.0 * 1.5) / np.sqrt(1 - (15.0 / 30.0) ** 4)
    x0_lead = s_e + 4.5

    def v_lead(t: float) -> float:
        return 15.0 - 4.0 * max(0.0, t - 3.0)

    def x_lead(t: float) -> float:
        return x0_lead + 15.0 * t - 2.0 * max(0.0, t - 3.0) ** 2

    instant = rear_run(open_fmu, 0.0, x_lead, v_lead, **params)
    late = rear_run(open_fmu, 0.8, x_lead, v_lead, **params)
    t = instant[:, 0]
    assert np.all(np.abs(instant[t <= 3.1 + 1e-9, 3]) < 1e-9) and instant[np.argmin(np.abs(t - 3.2)), 3] < -0.1
    assert np.all(np.abs(late[t <= 3.9 + 1e-9, 3]) < 1e-9) and late[np.argmin(np.abs(t - 4.0)), 3] < -0.1
    # Until the late driver acts, it drives on at 15 m/s: the closed form of constant speed.
    np.testing.assert_allclose(late[t <= 3.9 + 1e-9, 1], 15.0 * t[t <= 3.9 + 1e-9], rtol=0, atol=1e-6)


def test_rear_reaction_applies_the_acceleration_computed_t_reaction_earlier(open_fmu):
    # A leader standing 30 m ahead: the instant driver's first accelerations are its formula at
    # t = 0; the late one applies its initial acceleration (computed at t = 0) for t_reaction.
    params = dict(x0=0.0, v0=10.0, v_desired=20.0, time_headway=1.0, min_gap=2.0, length_lead=4.5, max_substep=0.01)
    late = rear_run(open_fmu, 0.5, lambda t: 34.5, lambda t: 0.0, **params)
    a0 = late[0, 3]
    s_star = 2.0 + 10.0 * 1.0 + 10.0 * 10.0 / (2 * np.sqrt(1.5 * 2.0))
    assert a0 == pytest.approx(max(-8.0, 1.5 * (1 - (10.0 / 20.0) ** 4 - (s_star / 30.0) ** 2)), rel=1e-12)
    t = late[:, 0]
    first = t <= 0.5 + 1e-9
    np.testing.assert_allclose(late[first, 2], 10.0 + a0 * t[first], rtol=0, atol=1e-9)
    np.testing.assert_allclose(late[first, 1], 10.0 * t[first] + 0.5 * a0 * t[first] ** 2, rtol=0, atol=1e-9)


def test_rear_reaction_longer_than_the_ring_is_refused(open_fmu):
    rear = open_fmu("RearDriver")
    rear.initialize(t_reaction=5.0, max_substep=0.01)
    with pytest.raises(FMICallException):
        for _ in range(60):
            rear.step(0.1)
    assert any("t_reaction = 5 s" in text for _, text in rear.messages)
