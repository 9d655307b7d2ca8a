"""The derived safe distances plugged into the pSTL monitor through the DerivedSignal contract."""

import numpy as np
import pytest

from pomsrl import monitor
from pomsrl.carfollowing.defaults import PAPER_SPEC
from pomsrl.carfollowing.safety import SafeDistanceError, SafeDistanceParams, safe_distance_signals
from pomsrl.monitor.errors import MonitorError


def test_online_monitor_uses_the_compiled_distances():
    params = SafeDistanceParams.uniform(8.0, eps_v=0.5, eps_d=1.0)
    signals = safe_distance_signals(params)
    by_name = {s.name: s.function for s in signals}
    m = monitor.OnlineMonitor(PAPER_SPEC, 0.1, derived=signals)
    rng = np.random.default_rng(3)
    rows = []
    for _ in range(60):
        row = {
            "v": rng.uniform(5, 30),
            "v_f": rng.uniform(5, 30),
            "v_b": rng.uniform(5, 30),
            "d_f": rng.uniform(0, 120),
            "d_b": rng.uniform(0, 120),
        }
        rows.append(row)
        rho = m.update(row)
    # Independent oracle: the spec's robustness computed directly from its definition.
    front = np.array([r["d_f"] - by_name["d_f_safe"](r["v"], r["v_f"]) for r in rows])
    rear = np.array([r["d_b"] - by_name["d_b_safe"](r["v_b"], r["v"]) for r in rows])
    window = 21  # [0, 2] s at dt = 0.1
    inner = [min(front[k], max(rear[max(0, k - window + 1) : k + 1])) for k in range(len(rows))]
    expected = min(inner[-window:])
    assert rho == pytest.approx(expected, abs=1e-9)


def test_errors_belong_to_the_monitor_family():
    assert issubclass(SafeDistanceError, MonitorError)
