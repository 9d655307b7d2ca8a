"""Every kind of bad scenario or misbehaving FMU gives a specific error naming what and where."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

import pytest

from pomsrl.carfollowing.controllers import ConstantController
from pomsrl.cosim.errors import FMULoadError, ScenarioError
from pomsrl.cosim.master import CoSimulation, NonFiniteSignal, StepFailed
from pomsrl.cosim.recording import load_trajectory
from pomsrl.cosim.scenario import load_scenario
from pomsrl.cosim.simulate import simulate


def open_sim(path: Path) -> CoSimulation:
    return CoSimulation(load_scenario(path))


def test_malformed_toml_reports_line(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("[simulation]\ndt = 0.1\nstop_time = = 3\n")
    with pytest.raises(ScenarioError, match=r"bad.toml: malformed TOML: .*line 3"):
        load_scenario(path)


def test_unknown_key_suggests_the_close_one(force_car_scenario) -> None:
    path = force_car_scenario(append='\n[termnation]\nx = "car.position"\n')
    with pytest.raises(
        ScenarioError, match=r"unknown key\(s\) termnation in .*; valid keys: .*; did you mean 'termination'\?"
    ):
        load_scenario(path)


def test_unknown_variable_suggests_close_names(force_car_scenario) -> None:
    path = force_car_scenario(append='speed = "car.speed_kph"\n')
    with pytest.raises(ScenarioError, match=r"has no variable 'speed_kph'; did you mean speed_kmh"):
        open_sim(path)


def test_unknown_instance(force_car_scenario) -> None:
    path = force_car_scenario(append='speed = "cart.speed_kmh"\n')
    with pytest.raises(ScenarioError, match=r"unknown instance 'cart'; did you mean 'car'"):
        load_scenario(path)


def test_connecting_to_a_non_input(force_car_scenario) -> None:
    path = force_car_scenario()
    text = 'connections = ["car.position -> car.speed_kmh"]\n' + path.read_text()
    path.write_text(text)
    with pytest.raises(ScenarioError, match=r"car.speed_kmh has causality 'output', not 'input'"):
        open_sim(path)


def test_type_mismatch(force_car_scenario) -> None:
    path = force_car_scenario(append='gear = "car.gear"\n')
    with pytest.raises(ScenarioError, match=r"car.gear is of type Integer; .*real numbers"):
        open_sim(path)


def test_algebraic_loop_is_refused(force_car_scenario) -> None:
    # pythonfmu declares outputs without 'dependencies': by the standard they depend on every input.
    path = force_car_scenario()
    path.write_text(
        'connections = ["car.position -> car.F_drive"]\n'
        + path.read_text().replace('{ var = "car.F_drive", gain = 1500.0, clamp = [0.0, 1e9] },', "")
    )
    with pytest.raises(ScenarioError, match=r"algebraic loop car.position -> car.F_drive -> car.position"):
        open_sim(path)


def test_input_driven_twice(force_car_scenario) -> None:
    path = force_car_scenario()
    path.write_text('connections = ["car.position -> car.F_drive"]\n' + path.read_text())
    with pytest.raises(
        ScenarioError,
        match=r"input car.F_drive is driven 2 times, by connections\[0\] \(car.position\) "
        r"and action 'acceleration' to\[0\]",
    ):
        open_sim(path)


@pytest.mark.parametrize(
    ("expression", "message"),
    [
        ("position + 1", r"bare name 'position'.*instance.variable"),
        ("hypot(car.position, 1)", r"unknown function 'hypot'"),
        ("car.position +* 2", r"cannot parse expression"),
        ("car.position if 1 else 2", r"is not allowed"),
        ("__import__('os')", r"unknown function '__import__'"),
    ],
)
def test_bad_expressions(force_car_scenario, expression: str, message: str) -> None:
    path = force_car_scenario(append=f'bad = "{expression}"\n')
    with pytest.raises(ScenarioError, match=message):
        load_scenario(path)


def test_missing_fmu_file(force_car_scenario, tmp_path: Path) -> None:
    path = force_car_scenario()
    path.write_text(path.read_text().replace(str(load_scenario(path).instances["car"].fmu), str(tmp_path / "nope.fmu")))
    with pytest.raises(FMULoadError, match=r"instance 'car': FMU file .*nope.fmu does not exist"):
        open_sim(path)


def test_corrupt_fmu(force_car_scenario, tmp_path: Path) -> None:
    corrupt = tmp_path / "corrupt.fmu"
    corrupt.write_bytes(b"this is not a zip archive")
    path = force_car_scenario()
    path.write_text(path.read_text().replace(str(load_scenario(path).instances["car"].fmu), str(corrupt)))
    with pytest.raises(FMULoadError, match=r"corrupt.fmu is not a valid FMU \(not a zip archive\)"):
        open_sim(path)


def _rewrite_fmu(source: Path, target: Path, *, drop_prefix: str = "", xml_edit=None) -> Path:
    with zipfile.ZipFile(source) as original, zipfile.ZipFile(target, "w") as copy:
        for item in original.infolist():
            if drop_prefix and item.filename.startswith(drop_prefix):
                continue
            data = original.read(item.filename)
            if item.filename == "modelDescription.xml" and xml_edit:
                data = xml_edit(data.decode()).encode()
            copy.writestr(item, data)
    return target


def test_model_exchange_only_fmu(force_car_scenario, force_car_fmu: Path, tmp_path: Path) -> None:
    me_only = _rewrite_fmu(
        force_car_fmu,
        tmp_path / "me.fmu",
        xml_edit=lambda xml: re.sub(r"<CoSimulation [^>]*/>", '<ModelExchange modelIdentifier="ForceCar"/>', xml),
    )
    path = force_car_scenario()
    path.write_text(path.read_text().replace(str(force_car_fmu), str(me_only)))
    with pytest.raises(FMULoadError, match=r"Model Exchange FMU without Co-Simulation"):
        open_sim(path)


def test_no_binary_for_this_platform(force_car_scenario, force_car_fmu: Path, tmp_path: Path) -> None:
    windows_only = _rewrite_fmu(force_car_fmu, tmp_path / "win.fmu", drop_prefix="binaries/linux64/")
    path = force_car_scenario()
    path.write_text(path.read_text().replace(str(force_car_fmu), str(windows_only)))
    with pytest.raises(FMULoadError, match=r"no binary binaries/linux64/ForceCar.so .*platforms in the FMU: win64"):
        open_sim(path)


def test_do_step_error_names_instance_and_time(force_car_scenario) -> None:
    with open_sim(force_car_scenario(extra=", fail_at_time = 0.5")) as sim:
        sim.reset()
        for _ in range(5):
            sim.step([0.0])
        with pytest.raises(StepFailed, match=r"instance 'car' .*doStep\(t=0.5, h=0.1\) failed at t=0.5 s") as caught:
            sim.step([0.0])
    assert caught.value.instance == "car" and caught.value.time == pytest.approx(0.5)


def test_refused_step_size_hints_at_dt(force_car_scenario) -> None:
    with open_sim(force_car_scenario(extra=", required_step = 0.05")) as sim:
        sim.reset()
        with pytest.raises(StepFailed, match=r"may refuse the communication step dt=0.1 s"):
            sim.step([0.0])


def test_nan_output_names_signal_and_variable(force_car_scenario) -> None:
    with open_sim(force_car_scenario(extra=", nan_at_time = 0.3")) as sim:
        sim.reset()
        sim.step([0.0])
        sim.step([0.0])
        with pytest.raises(NonFiniteSignal, match=r"signal 'x' = car.position is nan at t=0.3 s .*car.position=nan"):
            sim.step([0.0])


def test_simulate_keeps_the_data_recorded_before_a_failure(force_car_scenario, tmp_path: Path) -> None:
    scenario = load_scenario(force_car_scenario(extra=", fail_at_time = 1.0"))
    result = simulate(scenario, ConstantController(acceleration=-1.0), "constant", seed=3, out_dir=tmp_path / "run")
    assert result.error is not None and "instance 'car'" in result.error
    trajectory = load_trajectory(tmp_path / "run" / "trajectory.csv")
    assert len(trajectory["time"]) == 11  # t = 0.0 .. 1.0 reached, the failing step is not
    assert trajectory["time"][-1] == pytest.approx(1.0)
    # every row holds the action applied from it on; the last one, that of the step that failed
    assert list(trajectory["acceleration"]) == [-1.0] * 11
    assert (tmp_path / "run" / "signals.png").stat().st_size > 0  # not a car: the generic plot
    assert "seed = 3" in (tmp_path / "run" / "config.toml").read_text()


def test_huge_but_finite_signals_are_not_reported_as_non_finite(force_car_scenario) -> None:
    # 1e308 + 1e308 overflows the master's one-sum check; the values themselves are finite.
    path = force_car_scenario(extra=", start_position = 1e308", append='x_again = "car.position"\n')
    with open_sim(path) as sim:
        signals = sim.reset()
        assert signals[0] == 1e308 and signals[-1] == 1e308


def test_wrong_number_of_action_values(force_car_scenario) -> None:
    with open_sim(force_car_scenario()) as sim:
        sim.reset()
        with pytest.raises(ScenarioError, match=r"expected 1 action values \(acceleration\), got 2"):
            sim.step([0.0, 1.0])
