"""Holm's correction of the claims' p-values: hand-computed cases from Holm's step-down rule."""

from __future__ import annotations

import math

from pomsrl.app.experiments.stats import holm_adjusted


def test_holm_multiplies_the_kth_smallest_by_m_minus_k_and_keeps_the_order_monotone():
    # sorted: 0.005 * 4 = 0.02, 0.01 * 3 = 0.03, 0.03 * 2 = 0.06, 0.04 * 1 = 0.04 -> raised to 0.06
    adjusted = holm_adjusted([0.01, 0.04, 0.03, 0.005])
    assert [round(p, 12) for p in adjusted] == [0.03, 0.06, 0.06, 0.02]


def test_holm_caps_at_one_and_leaves_untested_claims_out_of_the_count():
    adjusted = holm_adjusted([0.6, float("nan"), 0.01])
    assert adjusted[0] == 0.6 and math.isnan(adjusted[1]) and adjusted[2] == 0.02  # m = 2, not 3
    assert holm_adjusted([0.5, 0.7, 0.9]) == [1.0, 1.0, 1.0]
    assert holm_adjusted([]) == []
