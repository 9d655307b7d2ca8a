"""A vehicle FMU built by another tool, with other variable names and units, swapped in by config."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.scenario import load_scenario


def closed_form_braking(v0: float, deceleration: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position and speed under constant deceleration until standstill (no reversing)."""
    t_stop = v0 / deceleration
    tc = np.minimum(t, t_stop)
    return v0 * tc - 0.5 * deceleration * tc**2, np.maximum(0.0, v0 - deceleration * t)


def test_acceleration_action_drives_force_inputs_through_adapters(force_car_scenario) -> None:
    scenario = load_scenario(force_car_scenario())
    with CoSimulation(scenario) as sim:
        sim.reset()
        rows = [sim.step([-6.0]) for _ in range(50)]
        brake = sim.read("car.F_brake")
        drive = sim.read("car.F_drive")
    assert brake == pytest.approx(6.0 * 1500.0)  # the gain -1500 turned -6 m/s2 into 9 kN of braking
    assert drive == 0.0  # and the clamp kept the propulsion force at zero
    t = np.arange(1, 51) * 0.1
    x, v = closed_form_braking(20.0, 6.0, t)
    np.testing.assert_allclose([r[0] for r in rows], x, atol=1e-9)
    np.testing.assert_allclose([r[1] for r in rows], v, atol=1e-9)  # km/h converted back to m/s


def test_positive_acceleration_uses_the_propulsion_force(force_car_scenario) -> None:
    with CoSimulation(load_scenario(force_car_scenario())) as sim:
        sim.reset()
        sim.step([2.0])
        assert sim.read("car.F_drive") == pytest.approx(3000.0)
        assert sim.read("car.F_brake") == 0.0
        assert sim.signal_dict()["v"] == pytest.approx(20.2)


def test_unit_conversion_adapter_on_a_connection(force_car_scenario, tmp_path) -> None:
    # Two cars: the second one's brake force is driven by the first one's speed in km/h,
    # converted to m/s and scaled: an arbitrary but checkable chain of adapters.
    base = force_car_scenario().read_text()
    text = base.replace(
        "[signals]",
        """
[instances.other]
fmu = "{fmu}"
parameters = {{ start_speed = 10.0 }}

[signals]
v_other = "other.speed_kmh / 3.6"
""".format(fmu=load_scenario(force_car_scenario()).instances["car"].fmu),
    )
    text = (
        'connections = [{ from = "car.speed_kmh", to = "other.F_brake", convert = "km/h -> m/s", gain = 100.0 }]\n'
        + text
    )
    path = tmp_path / "two_cars.toml"
    path.write_text(text)
    with CoSimulation(load_scenario(path)) as sim:
        assert sim.order == ["car", "other"]
        sim.reset()
        sim.step([0.0])
        # car keeps 20 m/s; the brake force on 'other' is 100 * 20 = 2000 N -> -4/3 m/s2
        assert sim.read("other.F_brake") == pytest.approx(2000.0)
        assert sim.signal_dict()["v_other"] == pytest.approx(10.0 - 0.1 * 2000.0 / 1500.0)


def test_reset_reproduces_an_episode_exactly(force_car_scenario) -> None:
    with CoSimulation(load_scenario(force_car_scenario())) as sim:
        runs = []
        for _ in range(3):
            sim.reset()
            runs.append([sim.step([math.sin(k / 5.0) * 4.0]) for k in range(40)])
    assert runs[0] == runs[1] == runs[2]


def test_start_value_overrides_apply_per_episode(force_car_scenario) -> None:
    with CoSimulation(load_scenario(force_car_scenario())) as sim:
        sim.reset(overrides={"car.start_speed": 10.0})
        assert sim.signal_dict()["v"] == pytest.approx(10.0)
        sim.reset()
        assert sim.signal_dict()["v"] == pytest.approx(20.0)
