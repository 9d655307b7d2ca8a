"""The paper's printed formulas, reproduced exactly (transcribed here independently)."""

import pytest

from pomsrl.carfollowing.safety import SafeDistanceParams, safe_distance_signals

# Values chosen so every operation is exact in binary floating point.
POINTS = [(12.0, 8.0, 4.0), (0.0, 16.0, 2.0), (32.0, 32.0, 30.0), (6.5, 0.25, 40.0)]


@pytest.mark.parametrize("eps", [0.0, 1.0, 0.5])
def test_printed_form_exactly(eps):
    t_react, a_max, v_max = 1.5, 4.0, 40.0
    params = SafeDistanceParams.uniform(a_max=a_max, t_react=t_react, eps_v=eps, v_max=v_max)
    front, rear = safe_distance_signals(params, "paper")
    assert (front.name, front.inputs, rear.name, rear.inputs) == ("d_f_safe", ("v", "v_f"), "d_b_safe", ("v_b", "v"))
    for v, v_f, v_b in POINTS:
        v_eps = v + eps
        printed_front = v_eps * t_react + v**2 / (2 * a_max) - v_f**2 / (2 * a_max)
        printed_rear = (v_max**2 - v_b**2) / (2 * a_max) - (v_eps * t_react + (v_max**2 - v**2) / (2 * a_max))
        assert front.function(v, v_f) == printed_front
        assert rear.function(v_b, v) == printed_rear


def test_paper_values_can_be_negative_and_ignore_eps_d():
    params = SafeDistanceParams.uniform(a_max=6.0, eps_d=3.0)
    front, rear = safe_distance_signals(params, "paper")
    assert front.function(10.0, 20.0) == pytest.approx(10 + 100 / 12 - 400 / 12)
    assert rear.function(10.0, 10.0) == pytest.approx(-10.0)  # (v^2 - v_b^2)/2a - v*t_react
