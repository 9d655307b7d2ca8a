"""The master on our own FMUs: step order, closed forms, fmpy's simulate_fmu as oracle, FMI 2 vs 3."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu

from pomsrl.app.cli import main
from pomsrl.carfollowing import DEFAULT_SCENARIO
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.scenario import load_scenario
from pomsrl.fmus.build import build_all, fmu_path


@pytest.fixture(scope="module", autouse=True)
def built_fmus() -> None:
    build_all()  # incremental: a no-op when the FMUs are up to date


def vehicle_scenario(tmp_path: Path, fmi_version: int = 2, tau_a: float = 0.0) -> Path:
    path = tmp_path / f"vehicle{fmi_version}.toml"
    path.write_text(f"""
[simulation]
dt = 0.1
stop_time = 10.0

[instances.ego]
fmu = "{fmu_path("Vehicle", fmi_version)}"
parameters = {{ v0 = 20.0, tau_a = {tau_a}, a_max = 8.0 }}

[actions.acceleration]
range = [-8.0, 3.0]
to = "ego.a_cmd"

[actions.steering]
range = [-0.5, 0.5]
to = "ego.steer_cmd"

[signals]
x = "ego.x"
v = "ego.v"
y = "ego.y"
psi = "ego.psi"
""")
    return path


def test_default_scenario_steps_in_dependency_order() -> None:
    with CoSimulation(load_scenario(DEFAULT_SCENARIO)) as sim:
        # rear reads ego; the sensor reads all three cars
        assert sim.order == ["ego", "front", "rear", "sensor"]


def test_braking_run_matches_the_closed_form(tmp_path: Path) -> None:
    with CoSimulation(load_scenario(vehicle_scenario(tmp_path))) as sim:
        sim.reset()
        rows = np.array([sim.step([-5.0, 0.0]) for _ in range(60)])
    t = np.arange(1, 61) * 0.1
    t_stop = 20.0 / 5.0
    tc = np.minimum(t, t_stop)
    np.testing.assert_allclose(rows[:, 0], 20.0 * tc - 2.5 * tc**2, atol=1e-9)
    np.testing.assert_allclose(rows[:, 1], np.maximum(0.0, 20.0 - 5.0 * t), atol=1e-9)


def test_master_agrees_with_fmpy_simulate_fmu(tmp_path: Path) -> None:
    """fmpy's own simulate_fmu, with the same piecewise-constant input, is the oracle."""
    commands = np.where(np.arange(50) < 20, 1.5, -4.0)
    with CoSimulation(load_scenario(vehicle_scenario(tmp_path, tau_a=0.3))) as sim:
        sim.reset()
        rows = np.array([sim.step([a, 0.02]) for a in commands])
    times = np.arange(50) * 0.1
    signal = np.array(
        list(zip(times, commands, np.full(50, 0.02))),
        dtype=[("time", np.float64), ("a_cmd", np.float64), ("steer_cmd", np.float64)],
    )
    reference = simulate_fmu(
        str(fmu_path("Vehicle")),
        stop_time=5.0,
        step_size=0.1,
        output_interval=0.1,
        start_values={"v0": 20.0, "tau_a": 0.3, "a_max": 8.0},
        input=signal,
        output=["x", "v", "y", "psi"],
    )
    # simulate_fmu's input is piecewise linear between samples; steps at the sample times
    # make it constant over each communication step, as in the master.
    for column, name in enumerate(["x", "v", "y", "psi"]):
        np.testing.assert_allclose(rows[:, column], reference[name][1:51], rtol=1e-12, atol=1e-12)


def test_fmi3_vehicle_gives_the_same_trajectory_as_fmi2(tmp_path: Path) -> None:
    trajectories = []
    for version in (2, 3):
        with CoSimulation(load_scenario(vehicle_scenario(tmp_path, version, tau_a=0.2))) as sim:
            assert sim.instances["ego"].fmi_version == version
            sim.reset()
            trajectories.append([sim.step([np.sin(k / 7.0) * 3.0, 0.05]) for k in range(80)])
    assert trajectories[0] == trajectories[1]


def test_seeded_resets_reproduce_and_differ() -> None:
    with CoSimulation(load_scenario(DEFAULT_SCENARIO)) as sim:

        def episode(seed: int) -> list[tuple[float, ...]]:
            sim.reset(seed)
            return [sim.step([0.5, 0.0]) for _ in range(200)]

        first, other, again = episode(7), episode(8), episode(7)
    assert first == again
    assert first != other


def test_simulate_command_writes_a_run_folder(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "run"
    assert main(["simulate", str(DEFAULT_SCENARIO), "--seed", "4", "--out", str(out)]) == 0
    for name in ("trajectory.csv", "trajectory.npz", "car_following.png", "config.toml", "summary.json"):
        assert (out / name).stat().st_size > 0, name
    printed = capsys.readouterr().out
    assert "car_following: 300 steps" in printed and "min d_f_true" in printed


def test_simulate_command_reports_a_bad_scenario(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[simulation]\ndt = -1\n[instances.a]\nfmu = 'x.fmu'\n")
    assert main(["simulate", str(bad)]) == 1
    assert "dt must be a positive, finite number of seconds, got -1" in capsys.readouterr().err


def test_closing_a_never_started_simulation_logs_no_fmu_error(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    # fmi2Terminate is not allowed before initialisation; our framework would log it as an error.
    with caplog.at_level("DEBUG", logger="pomsrl.cosim.fmu"):
        CoSimulation(load_scenario(vehicle_scenario(tmp_path))).close()
        with CoSimulation(load_scenario(vehicle_scenario(tmp_path))) as sim:
            sim.reset()
    assert not [r for r in caplog.records if r.levelname == "ERROR"], caplog.text


def test_episode_draws_follow_the_splitmix64_reference_sequence() -> None:
    from pomsrl.cosim.master import splitmix64

    # Reference outputs of SplitMix64 from state 0 (Vigna's splitmix64.c): 0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4
    state, first = splitmix64(0)
    state, second = splitmix64(state)
    assert first == (0xE220A8397B1DCDAF >> 11) * 2.0**-53
    assert second == (0x6E789E6AA1B965F4 >> 11) * 2.0**-53
    with CoSimulation(load_scenario(DEFAULT_SCENARIO)) as sim:
        drawn = sim.start_values(0)
        low, high = 30.0, 50.0  # "front.x0" = [30.0, 50.0], the third entry of [randomize]
        _, u1 = splitmix64(0)
        _, u3 = splitmix64(splitmix64(splitmix64(0)[0])[0])
        assert drawn["front"]["seed"] == int(u1 * (2**31 - 1))
        assert drawn["front"]["x0"] == low + u3 * (high - low)


def test_refused_start_value_after_an_episode_reports_time_zero(tmp_path: Path) -> None:
    from pomsrl.cosim.errors import FMUStepError

    with CoSimulation(load_scenario(vehicle_scenario(tmp_path))) as sim:
        sim.reset()
        for _ in range(15):
            sim.step([0.0, 0.0])
        with pytest.raises(FMUStepError, match=r"instance 'ego'.* at t=0 s") as caught:
            sim.reset(overrides={"ego.wheelbase": 0.0})  # within min/max, refused by the FMU (> 0)
    assert caught.value.time == 0.0
