"""Bad safe-distance parameters are refused with messages that name the field and the fix."""

import math

import pytest

from pomsrl.carfollowing.safety import SafeDistanceError, SafeDistanceParams, safe_distance_signals
from pomsrl.errors import PomsrlError


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("b_front_max", -4.0, "b_front_max=-4.0 must be > 0"),
        ("b_ego_min", 0.0, "b_ego_min=0.0 must be > 0 (a car that cannot brake"),
        ("t_react", 0.0, "t_react=0.0 must be > 0 (a zero reaction time"),
        ("a_react", -1.0, "a_react=-1.0 must be >= 0"),
        ("eps_v", -0.5, "eps_v=-0.5 must be >= 0"),
        ("eps_d", math.nan, "eps_d=nan must be finite"),
        ("v_max", True, "v_max=True must be a number"),
    ],
)
def test_bad_field_is_named(field, value, message):
    with pytest.raises(SafeDistanceError, match=None) as caught:
        SafeDistanceParams.uniform(8.0, **{field: value})
    assert message in str(caught.value)
    assert isinstance(caught.value, PomsrlError)


def test_all_problems_reported_at_once():
    with pytest.raises(SafeDistanceError) as caught:
        SafeDistanceParams.uniform(8.0, t_react=-1.0, b_rear_min=-2.0)
    assert "t_react=-1.0" in str(caught.value) and "b_rear_min=-2.0" in str(caught.value)


def test_guaranteed_braking_above_strongest_is_refused():
    with pytest.raises(SafeDistanceError, match="b_ego_min=9.0 exceeds b_ego_max=8.0"):
        SafeDistanceParams.uniform(8.0, b_ego_min=9.0, b_ego_max=8.0)


def test_pairs_pick_the_rss_limits():
    params = SafeDistanceParams.uniform(8.0, b_ego_min=4.0, b_ego_max=8.0, b_front_max=7.0, b_rear_min=3.0)
    front, rear = params.pair("d_f_safe"), params.pair("d_b_safe")
    assert (front.b_follow, front.b_lead) == (4.0, 7.0)
    assert (rear.b_follow, rear.b_lead) == (3.0, 8.0)
    with pytest.raises(SafeDistanceError, match="unknown safe-distance signal 'd_x'"):
        params.pair("d_x")


def test_paper_variant_needs_one_braking_limit_and_no_reaction_acceleration():
    with pytest.raises(SafeDistanceError, match=r"SafeDistanceParams.uniform\(a_max=...\)"):
        safe_distance_signals(SafeDistanceParams.uniform(8.0, b_front_max=6.0), "paper")
    with pytest.raises(SafeDistanceError, match="set a_react=0 for variant 'paper'"):
        safe_distance_signals(SafeDistanceParams.uniform(8.0, a_react=2.0), "paper")
    assert SafeDistanceParams.uniform(a_max=7.0, t_react=0.5).paper_a_max() == 7.0


def test_unknown_variant():
    with pytest.raises(SafeDistanceError, match="unknown safe-distance variant 'rss'; known: derived, paper"):
        safe_distance_signals(SafeDistanceParams.uniform(8.0), "rss")
