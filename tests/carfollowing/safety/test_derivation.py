"""The CasADi derivation against hand-computed values, the closed form, and RSS."""

import casadi as ca
import numpy as np
import pytest

from pomsrl.carfollowing.safety import SafeDistanceParams, jacobian_function
from pomsrl.monitor.safety.closed_form import closed_form_distance, rss_distance
from pomsrl.monitor.safety.kinematics import PAIR_INPUTS, pair_function
from pomsrl.monitor.safety.samples import SAMPLE_BOX, boundary_samples, random_samples


def pair(v_follow, v_lead, t_react=1.0, a_react=0.0, b_follow=6.0, b_lead=6.0, eps_v=0.0, eps_d=0.0):
    return float(pair_function()(v_follow, v_lead, t_react, a_react, b_follow, b_lead, eps_v, eps_d))


@pytest.mark.parametrize(
    ("args", "expected", "why"),
    [
        ((20, 10), 20 + 400 / 12 - 100 / 12, "RSS: reaction 20 m + stopping 33.3 m - 8.3 m"),
        ((20, 10, 1.0, 2.0), 21 + 22**2 / 12 - 100 / 12, "accelerates to 22 m/s during the reaction"),
        ((10, 20), 0.0, "leader faster: clipped at zero"),
        ((20, 10, 1.0, 0.0, 6.0, 6.0, 1.0, 0.5), 21 + 441 / 12 - 81 / 12 + 0.5, "worst-case eps"),
        ((0, 0.5, 1.0, 0.0, 6.0, 6.0, 1.0, 0.0), 1 + 1 / 12, "leader's worst speed clips at 0"),
        ((34, 30, 1.0, 0.0, 8.0, 4.0), 14.0, "closest approach at t=3 s: 86 m - 72 m"),
        ((0, 0, 0.5, 3.0), 0.375 + 1.5**2 / 12, "starts at rest, accelerates during reaction"),
    ],
)
def test_hand_computed_values(args, expected, why):
    assert pair(*args) == pytest.approx(expected, rel=1e-12, abs=1e-12), why


def test_closest_approach_beats_rss_at_rest():
    # v_f=34, v_l=30, b_follow=8 > b_lead=4, rho=1: RSS's at-rest formula says -6.25 -> 0 m.
    assert float(rss_distance(34, 30, 1.0, 0.0, 8.0, 4.0, 0.0, 0.0)) == 0.0
    assert pair(34, 30, 1.0, 0.0, 8.0, 4.0) == pytest.approx(14.0)


def evaluate(samples):
    mapped = pair_function().map(len(samples["v_follow"]))
    return np.asarray(mapped(*[samples[k][None] for k in PAIR_INPUTS])).ravel()


def test_matches_closed_form_at_random_points():
    s = random_samples(3000, np.random.default_rng(7))
    expected = closed_form_distance(*(s[k] for k in PAIR_INPUTS))
    np.testing.assert_allclose(evaluate(s), expected, rtol=1e-10, atol=1e-10)


def test_matches_closed_form_on_switching_surfaces():
    for name, s in boundary_samples(100, np.random.default_rng(8)).items():
        expected = closed_form_distance(*(s[k] for k in PAIR_INPUTS))
        np.testing.assert_allclose(evaluate(s), expected, rtol=1e-10, atol=1e-10, err_msg=name)


def test_equals_rss_when_follower_brakes_no_harder():
    s = random_samples(3000, np.random.default_rng(9))
    s["b_follow"] = np.minimum(s["b_follow"], s["b_lead"])
    np.testing.assert_allclose(evaluate(s), rss_distance(*(s[k] for k in PAIR_INPUTS)), rtol=1e-10, atol=1e-10)


def test_sample_box_covers_every_input():
    assert set(SAMPLE_BOX) == set(PAIR_INPUTS)


def test_jacobian_matches_finite_differences_and_vanishes_when_clipped():
    params = SafeDistanceParams.uniform(8.0, eps_v=0.5, eps_d=0.25, b_ego_min=7.0, b_ego_max=7.0, b_front_max=5.0)
    jac = jacobian_function(params, "d_f_safe")
    for point in ((25.0, 20.0), (12.0, 3.0), (30.0, 29.0)):
        value, gradient = jac(*point, 0.5, 0.25)
        h = 1e-6
        numeric = []
        for i in range(4):
            up, down = [*point, 0.5, 0.25], [*point, 0.5, 0.25]
            up[i] += h
            down[i] -= h
            numeric.append((float(jac(*up)[0]) - float(jac(*down)[0])) / (2 * h))
        np.testing.assert_allclose(np.asarray(gradient).ravel(), numeric, rtol=1e-5, atol=1e-6)
    value, gradient = jac(5.0, 30.0, 0.5, 0.25)
    assert float(value) == 0.25
    assert np.asarray(gradient).ravel().tolist() == [0.0, 0.0, 0.0, 1.0]


def test_derivation_is_symbolic_in_every_input():
    f = pair_function()
    assert f.name_in() == list(PAIR_INPUTS)
    symbols = [ca.SX.sym(k) for k in PAIR_INPUTS]
    assert ca.depends_on(f(*symbols), ca.vertcat(*symbols))
