"""FMI-correct start values and initialisation with third-party FMUs.

ThrottleCar (pythonfmu) computes its outputs only on leaving initialisation mode and keeps its
speed in a local fixed by its own initial equation; our Vehicle FMU (FMI 2 and 3) has an
output that depends on its input at initialisation when it has no acceleration lag.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from pomsrl.cosim.errors import ScenarioError
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.scenario import load_scenario
from pomsrl.fmus.build import build_all, fmu_path


@pytest.fixture(scope="module", autouse=True)
def built_fmus() -> None:
    build_all()  # incremental: a no-op when the FMUs are up to date


def throttle_car_with_sensor(tmp_path: Path, fmu: Path, car_parameters: str = "s0 = 5.0, speed0 = 18.4") -> Path:
    """ThrottleCar behind a lead Vehicle, both measured by our Sensor FMU (no noise)."""
    path = tmp_path / "throttle_car.toml"
    path.write_text(f"""
connections = [
    "car.speed -> sensor.v_true",
    "lead.x - lead.length - car.s -> sensor.d_f_true",
]

[simulation]
dt = 0.1
stop_time = 5.0

[instances.sensor]
fmu = "pomsrl:Sensor.fmu"

[instances.car]
fmu = "{fmu}"
parameters = {{ {car_parameters} }}

[instances.lead]
fmu = "pomsrl:Vehicle.fmu"
parameters = {{ x0 = 30.0, v0 = 15.0, length = 4.5 }}

[signals]
v = "sensor.v"
d_f = "sensor.d_f"
v_true = "car.speed"
d_f_true = "lead.x - lead.length - car.s"
""")
    return path


# -- item 1: start values the FMU would ignore are refused ------------------------------------


def test_a_start_value_on_a_calculated_local_is_refused_naming_what_can_be_set(tmp_path, throttle_car_fmu) -> None:
    path = throttle_car_with_sensor(tmp_path, throttle_car_fmu, car_parameters="v = 20.0")
    with pytest.raises(ScenarioError) as error:
        CoSimulation(load_scenario(path))
    message = str(error.value)
    assert "[instances.car] parameters" in message  # where
    assert "cannot give car.v a start value" in message  # what
    assert "causality 'local', variability 'continuous', initial 'calculated'" in message  # why
    assert "parameters: s0, speed0, a_drive_max, a_brake_max" in message  # what to set instead


def test_a_randomised_start_value_on_an_output_is_refused(tmp_path, throttle_car_fmu) -> None:
    path = throttle_car_with_sensor(tmp_path, throttle_car_fmu)
    path.write_text(path.read_text() + '\n[randomize]\n"car.speed" = [10.0, 20.0]\n')
    with pytest.raises(ScenarioError, match=r"\[randomize\]: cannot give car.speed a start value: it is an output"):
        CoSimulation(load_scenario(path))


def test_a_start_value_override_is_checked_too(tmp_path, throttle_car_fmu) -> None:
    with CoSimulation(load_scenario(throttle_car_with_sensor(tmp_path, throttle_car_fmu))) as sim:
        with pytest.raises(ScenarioError, match=r"cannot give car.v a start value"):
            sim.reset(overrides={"car.v": 3.0})
        assert sim.reset(overrides={"car.speed0": 3.0})[0] == pytest.approx(3.0)


# -- item 2: the first sample describes the initialised system ----------------------------------


def test_outputs_computed_on_leaving_initialisation_reach_the_sensor_at_t0(tmp_path, throttle_car_fmu) -> None:
    with CoSimulation(load_scenario(throttle_car_with_sensor(tmp_path, throttle_car_fmu))) as sim:
        assert sim.order == ["car", "lead", "sensor"]
        first = sim.reset()
        signals = sim.signal_dict()
        assert signals["v_true"] == 18.4  # the car drives from the start
        assert signals["v"] == 18.4  # and the sensor says so (was 0: stale)
        assert signals["d_f_true"] == 30.0 - 4.5 - 5.0
        assert signals["d_f"] == signals["d_f_true"]  # was 5 m too large: the unsafe direction
        sim.step([])
        assert sim.signal_dict()["v"] == 18.4  # the sensor holds the values of t_k (Gauss-Seidel)
        assert sim.reset() == first  # and every episode starts the same


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_initialisation_iterates_when_outputs_depend_on_inputs(tmp_path, fmi_version) -> None:
    # With tau_a = 0 the Vehicle's a(0) is its commanded a_cmd(0): an output that depends on an
    # input at initialisation. ego and lead read each other (a cycle), so ego, declared first,
    # is initialised before lead's speed is known; one more pass fixes a(0).
    path = tmp_path / f"cycle{fmi_version}.toml"
    path.write_text(f"""
connections = [
    "0.1 * (lead.v - ego.v) -> ego.a_cmd",
    "ego.a -> lead.a_cmd",
]

[simulation]
dt = 0.1
stop_time = 2.0

[instances.ego]
fmu = "{fmu_path("Vehicle", fmi_version)}"
parameters = {{ v0 = 20.0, tau_a = 0.0 }}

[instances.lead]
fmu = "{fmu_path("Vehicle", fmi_version)}"
parameters = {{ x0 = 30.0, v0 = 10.0, tau_a = 0.2 }}

[signals]
a = "ego.a"
a_cmd = "0.1 * (lead.v - ego.v)"
""")
    with CoSimulation(load_scenario(path)) as sim:
        assert sim.order == ["ego", "lead"]
        sim.reset()
        assert sim.signal_dict() == {"a": -1.0, "a_cmd": -1.0}  # was a = 0: computed before lead.v was known
