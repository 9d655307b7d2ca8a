"""The derived distance against the project's real Vehicle FMU (built incrementally here)."""

from pathlib import Path

import pytest

from pomsrl.carfollowing.safety.fmu_check import FmuManoeuvre, VehiclePair
from pomsrl.carfollowing.safety.verify import check_fmu
from pomsrl.fmus.build import build_all, fmu_path


@pytest.fixture(scope="module")
def vehicle() -> Path:
    build_all()
    return fmu_path("Vehicle")


def test_stopping_distance_on_the_fmu(vehicle):
    pair = VehiclePair(vehicle)
    try:
        # Follower 20 m/s, 1 s at constant speed, then 5 m/s^2; leader parked: 20 + 40 = 60 m.
        gain = pair.max_gain(20.0, 0.0, FmuManoeuvre(1.0, 0.0, 5.0, 5.0, 0.0), dt=0.05)
        assert gain == pytest.approx(60.0, abs=1e-9)
        # Reset and rerun on the same instances: same answer.
        assert pair.max_gain(20.0, 0.0, FmuManoeuvre(1.0, 0.0, 5.0, 5.0, 0.0), dt=0.05) == gain
    finally:
        pair.close()


def test_fmu_checks_pass_on_a_coarse_grid(vehicle):
    checks = check_fmu(vehicle, step=20.0)
    assert [c.passed for c in checks] == [True, True], [c.detail for c in checks]
    assert checks[0].metrics["max_error_m"] < 1e-3
    assert checks[1].metrics["max_margin_m"] == pytest.approx(0.16, abs=1e-3)


def test_reaction_off_the_step_is_refused(vehicle, tmp_path):
    from pomsrl.monitor.safety import SafeDistanceError

    pair = VehiclePair(vehicle)
    try:
        with pytest.raises(SafeDistanceError, match="t_command=0.55 is not a multiple of dt=0.1"):
            pair.max_gain(10.0, 0.0, FmuManoeuvre(0.55, 0.0, 5.0, 5.0, 0.0), dt=0.1)
    finally:
        pair.close()
    with pytest.raises(SafeDistanceError, match="does not exist; build it with `pomsrl fmus build`"):
        VehiclePair(tmp_path / "Vehicle.fmu")
