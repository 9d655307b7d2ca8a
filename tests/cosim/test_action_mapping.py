"""An action mapped non-linearly onto one input, and actions that declare units.

ThrottleCar (pythonfmu) takes one pedal in [-1, 1]: +1 is 3 m/s2 of throttle, -1 is 8 m/s2 of
braking. An acceleration action reaches it through an expression, so the action stays an
acceleration in m/s2 and the IDM baseline can drive it; an action that *is* the pedal cannot.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pomsrl.app.cli import main
from pomsrl.carfollowing.controllers import make_controller
from pomsrl.cosim.errors import ScenarioError
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.scenario import load_scenario

PEDAL = "max(acceleration, 0) / 3 + min(acceleration, 0) / 8"


def pedal_scenario(tmp_path: Path, fmu: Path, action: str) -> Path:
    path = tmp_path / "pedal.toml"
    path.write_text(f"""
[simulation]
dt = 0.1
stop_time = 3.0

[instances.car]
fmu = "{fmu}"
parameters = {{ speed0 = 20.0 }}

[actions.acceleration]
{action}

[signals]
s = "car.s"
v = "car.speed"
""")
    return path


MAPPED = 'quantity = "acceleration"\nunit = "m/s2"\nrange = [-8.0, 3.0]\ncenter = 0.0\n'
MAPPED += f'to = [{{ var = "car.throttle_brake", expression = "{PEDAL}" }}]'


def test_an_expression_maps_the_acceleration_onto_one_pedal(tmp_path, throttle_car_fmu) -> None:
    with CoSimulation(load_scenario(pedal_scenario(tmp_path, throttle_car_fmu, MAPPED))) as sim:
        sim.reset()
        braking = [sim.step([-6.0]) for _ in range(10)]
        assert sim.read("car.throttle_brake") == -0.75  # -6 m/s2 is three quarters of the brake
        driving = [sim.step([1.5]) for _ in range(10)]
        assert sim.read("car.throttle_brake") == 0.5  # 1.5 m/s2 is half the throttle
    t = np.arange(1, 11) * 0.1
    np.testing.assert_allclose([r[1] for r in braking], 20.0 - 6.0 * t, rtol=0, atol=1e-12)
    np.testing.assert_allclose([r[1] for r in driving], 14.0 + 1.5 * t, rtol=0, atol=1e-12)
    np.testing.assert_allclose([r[0] for r in braking], 20.0 * t - 3.0 * t**2, rtol=0, atol=1e-12)


def test_two_targets_on_one_input_are_refused_naming_the_action(tmp_path, throttle_car_fmu) -> None:
    action = 'unit = "m/s2"\nrange = [-8.0, 3.0]\nto = [\n'
    action += '  { var = "car.throttle_brake", gain = 0.3333, clamp = [0.0, 1.0] },\n'
    action += '  { var = "car.throttle_brake", gain = 0.125, clamp = [-1.0, 0.0] },\n]'
    with pytest.raises(ScenarioError) as error:
        load_scenario(pedal_scenario(tmp_path, throttle_car_fmu, action))
    message = str(error.value)
    assert (
        "input car.throttle_brake is driven 2 times, by action 'acceleration' to[0] and action 'acceleration' to[1]"
        in message
    )
    assert 'expression = "max(acceleration, 0) / 3 + min(acceleration, 0) / 8"' in message  # how to write it
    assert "connection" not in message  # the old, wrong reason


def test_an_expression_names_only_actions_and_instance_variables(tmp_path, throttle_car_fmu) -> None:
    action = MAPPED.replace(PEDAL, "accel / 3")
    with pytest.raises(ScenarioError, match=r"bare name 'accel' .*the names here are the actions \(acceleration\)"):
        load_scenario(pedal_scenario(tmp_path, throttle_car_fmu, action))


# -- item 5: controllers check the unit of the action they drive ---------------------------------


def test_a_controller_accepts_an_acceleration_mapped_onto_the_pedal(tmp_path, throttle_car_fmu) -> None:
    scenario = load_scenario(pedal_scenario(tmp_path, throttle_car_fmu, MAPPED))
    assert scenario.actions["acceleration"].unit == "m/s2"
    make_controller("constant", tuple(scenario.signals), scenario.actions)  # accepted: same unit


def test_a_controller_refuses_an_action_in_another_unit(tmp_path, throttle_car_fmu) -> None:
    pedal = 'quantity = "throttle/brake pedal"\nunit = "1"\nrange = [-1.0, 1.0]\nto = "car.throttle_brake"'
    scenario = load_scenario(pedal_scenario(tmp_path, throttle_car_fmu, pedal))
    with pytest.raises(ScenarioError) as error:
        make_controller("idm", tuple(scenario.signals), scenario.actions)
    message = str(error.value)
    assert (
        "'idm' writes action 'acceleration' in m/s2, but [actions.acceleration] is throttle/brake pedal in 1" in message
    )
    assert "target expression" in message  # the fix


def test_simulate_refuses_an_action_without_a_unit(tmp_path, throttle_car_fmu, capsys) -> None:
    undeclared = f'range = [-8.0, 3.0]\nto = [{{ var = "car.throttle_brake", expression = "{PEDAL}" }}]'
    path = pedal_scenario(tmp_path, throttle_car_fmu, undeclared)
    assert main(["simulate", str(path), "--controller", "constant", "--out", str(tmp_path / "run")]) == 1
    assert "[actions.acceleration] declares no unit, and 'constant' writes it in m/s2: add unit = \"m/s2\"" in (
        capsys.readouterr().err
    )
    assert not (tmp_path / "run").exists()  # refused before anything ran
