"""The worst-case simulator against closed forms of single manoeuvres."""

import numpy as np
import pytest

from pomsrl.monitor.safety.simulate import Manoeuvres, simulate_min_gap, simulate_min_gap_euler


def required(v_follow, v_lead, dt=0.1, **limits):
    kw = {"t_react": 1.0, "a_react": 0.0, "b_follow": 6.0, "b_lead": 6.0, **limits}
    return float(-simulate_min_gap(Manoeuvres(np.array([0.0]), v_follow, v_lead, **kw), dt)[0])


def test_stationary_leader_is_the_stopping_distance():
    # 20 m/s, 1 s reaction, 5 m/s^2: 20 + 400/10 = 60 m, for any step size.
    for dt in (0.1, 0.3, 2.0):
        assert required(20.0, 0.0, dt, b_follow=5.0) == pytest.approx(60.0, abs=1e-12)


def test_reaction_end_off_the_grid_is_an_event():
    # t_react = 0.25 s with dt = 0.1: 0.25*10 + 100/12 travelled against a parked leader.
    assert required(10.0, 0.0, 0.1, t_react=0.25) == pytest.approx(2.5 + 100 / 12, abs=1e-12)


def test_closest_approach_inside_a_step():
    # Minimum at t = 3 s (14 m gained); with dt = 2 s it lies inside a step.
    assert required(34.0, 30.0, 2.0, b_follow=8.0, b_lead=4.0) == pytest.approx(14.0, abs=1e-12)


def test_no_reversing_and_overlap_is_a_collision():
    m = Manoeuvres(np.array([5.0, -0.1]), np.array([0.0, 0.0]), np.array([3.0, 0.0]), 1.0, 0.0, 6.0, 6.0)
    lowest, times, gaps = simulate_min_gap(m, 0.1, record=True)
    assert lowest[0] == 5.0 and lowest[1] == -0.1
    assert gaps[-1, 0] == pytest.approx(5.0 + 9.0 / 12)  # the leader stops after 0.75 m and stays


def test_semi_implicit_euler_misses_a_collision():
    # Exactly 1 cm short of the stopping distance: the exact scheme collides, Euler does not.
    m = Manoeuvres(np.array([60.0 - 0.01]), 20.0, 0.0, 1.0, 0.0, 5.0, 5.0)
    assert simulate_min_gap(m, 0.1)[0] < 0
    assert simulate_min_gap_euler(m, 0.1)[0] >= 0
