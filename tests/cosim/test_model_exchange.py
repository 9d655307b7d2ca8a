"""Model Exchange FMUs in the master: CVode equal to fmpy.simulate_fmu, Euler to a hand Euler, the refusals."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu

from pomsrl.cosim.errors import FMULoadError, ScenarioError
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.scenario import scenario_from_dict
from pomsrl.cosim.shipped import CARTPOLE_SCENARIO, shipped_scenario
from pomsrl.cosim.simulate import simulate
from pomsrl.fmus.build import SOURCE_DIR, build_all, build_folder, fmu_path

STATE = ("x", "x_dot", "theta", "theta_dot")
START = {"x0": 0.1, "x_dot0": -0.3, "theta0": 0.15, "theta_dot0": 0.2}
FORCE = 2.5


@pytest.fixture(scope="session")
def cartpole() -> Path:
    """pomsrl's CartPole.fmu (Co-Simulation and Model Exchange)."""
    build_all()
    return fmu_path("CartPole")


@pytest.fixture(scope="session")
def me_only(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """CartPole built with Model Exchange only (FMI 2 at the path, FMI 3 under fmi3/)."""
    root = tmp_path_factory.mktemp("me-only")
    model = root / "src" / "CartPole"
    shutil.copytree(SOURCE_DIR / "CartPole", model)
    toml = model / "model.toml"
    toml.write_text(
        toml.read_text().replace('interfaces = ["co-simulation", "model-exchange"]', 'interfaces = ["model-exchange"]')
    )
    build_folder(model, root / "CartPole.fmu")
    return root / "CartPole.fmu"


def _scenario(fmu: Path, stop_time: float = 2.0, dt: float = 0.02, **instance: object):
    raw = {
        "simulation": {"dt": dt, "stop_time": stop_time},
        "instances": {"pole": {"fmu": str(fmu), "parameters": dict(START), **instance}},
        "actions": {"force": {"range": [-10.0, 10.0], "unit": "N", "to": "pole.force"}},
        "signals": {name: f"pole.{name}" for name in STATE},
    }
    return scenario_from_dict(raw, base_dir=fmu.parent, name="cartpole")


def _run(scenario, force: float = FORCE) -> np.ndarray:
    with CoSimulation(scenario) as sim:
        rows = [sim.reset()]
        for _ in range(scenario.steps):
            rows.append(sim.step([force]))
    return np.array(rows)


def _derivatives(state: np.ndarray, force: float) -> np.ndarray:
    """gymnasium's CartPole-v1 equations with its default parameters, written again here."""
    x, x_dot, theta, theta_dot = state
    total_mass, polemass_length = 1.1, 0.05
    temp = (force + polemass_length * theta_dot**2 * math.sin(theta)) / total_mass
    thetaacc = (9.8 * math.sin(theta) - math.cos(theta) * temp) / (
        0.5 * (4.0 / 3.0 - 0.1 * math.cos(theta) ** 2 / total_mass)
    )
    xacc = temp - polemass_length * thetaacc * math.cos(theta) / total_mass
    return np.array([x_dot, xacc, theta_dot, thetaacc])


@pytest.mark.parametrize("which", ["both", "me-only"])
def test_cvode_equals_fmpy_simulate_fmu(cartpole, me_only, which):
    fmu = cartpole if which == "both" else me_only
    got = _run(_scenario(fmu, solver="cvode", tolerance=1e-10))
    reference = simulate_fmu(
        str(fmu),
        fmi_type="ModelExchange",
        solver="CVode",
        relative_tolerance=1e-10,
        stop_time=2.0,
        output_interval=0.02,
        start_values={**START, "force": FORCE},
        output=list(STATE),
    )
    expected = np.column_stack([reference[name] for name in STATE])
    assert expected.shape == got.shape
    relative = np.abs(got - expected) / np.max(np.abs(expected), axis=0)
    assert np.max(relative) <= 1e-6


def test_euler_equals_a_hand_euler(me_only):
    got = _run(_scenario(me_only, solver="euler", step=0.005))
    state = np.array([START[f"{name}0"] for name in STATE])
    expected = [state]
    for _ in range(100):
        for _ in range(4):
            state = state + 0.005 * _derivatives(state, FORCE)
        expected.append(state)
    assert np.max(np.abs(got - np.array(expected))) <= 1e-12


def test_euler_at_tau_equals_the_co_simulation_fmu(cartpole):
    co_simulation = _run(_scenario(cartpole))
    model_exchange = _run(_scenario(cartpole, solver="euler"))
    assert np.max(np.abs(co_simulation - model_exchange)) <= 1e-12


def test_fmi3_model_exchange_equals_fmi2(me_only):
    fmi2 = _run(_scenario(me_only, solver="cvode", tolerance=1e-8))
    fmi3 = _run(_scenario(me_only.parent / "fmi3" / me_only.name, solver="cvode", tolerance=1e-8))
    assert np.array_equal(fmi2, fmi3)


def test_reset_restarts_the_solver(me_only):
    scenario = _scenario(me_only, solver="cvode", tolerance=1e-8, stop_time=0.4)
    with CoSimulation(scenario) as sim:
        runs = []
        for _ in range(2):
            rows = [sim.reset()]
            rows += [sim.step([FORCE]) for _ in range(scenario.steps)]
            runs.append(rows)
    assert runs[0] == runs[1]


def test_model_exchange_only_fmu_without_solver_names_the_option(me_only):
    with pytest.raises(FMULoadError, match=r"Model Exchange FMU without Co-Simulation.*solver = 'cvode' or 'euler'"):
        CoSimulation(_scenario(me_only))


def test_solver_on_a_co_simulation_only_fmu_is_refused():
    build_all()
    with pytest.raises(FMULoadError, match=r"no Model Exchange interface.*names solver 'euler'"):
        CoSimulation(_scenario(fmu_path("Vehicle"), solver="euler"))


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"solver": "rk4"}, r"solver 'rk4' is not one of 'cvode', 'euler'"),
        ({"tolerance": 1e-6}, r"solver None is not one of .*tolerance given without solver"),
        ({"solver": "euler", "tolerance": 1e-6}, r"tolerance do\(es\) not apply to solver 'euler'"),
        ({"solver": "euler", "step": 0.03}, r"Euler step 0.03 s must divide the communication step dt = 0.02 s"),
        ({"solver": "cvode", "tolerance": 2.0}, r"tolerance must be a relative tolerance in \(0, 1\)"),
    ],
)
def test_bad_solver_options_are_refused(me_only, options, message):
    with pytest.raises(ScenarioError, match=message):
        _scenario(me_only, **options)


def test_a_co_simulation_step_that_is_no_multiple_of_tau_fails_the_step(cartpole):
    with pytest.raises(Exception, match=r"doStep\(t=0, h=0.03\) failed"):
        _run(_scenario(cartpole, dt=0.03, stop_time=0.3))


class ConstantForce:
    """A constant force on the cart (the car-following controllers write accelerations)."""

    required_signals: tuple[str, ...] = ()

    def act(self, signals):
        return {"force": 1.0}


def test_shipped_scenario_runs_with_a_constant_force(cartpole, tmp_path):
    from pomsrl.cosim.scenario import load_scenario

    assert shipped_scenario("cartpole") == CARTPOLE_SCENARIO
    scenario = load_scenario(CARTPOLE_SCENARIO)
    result = simulate(scenario, ConstantForce(), "constant-force", seed=0, out_dir=tmp_path / "run")
    assert result.error is None
    assert result.terminated_by == "pole_fell"  # a constant push topples the pole within the episode
    assert 0 < result.steps < scenario.steps
    raw = tomllib.loads(CARTPOLE_SCENARIO.read_text())
    raw["instances"]["pole"]["solver"] = "cvode"
    cvode = scenario_from_dict(raw, base_dir=CARTPOLE_SCENARIO.parent, name="cartpole")
    assert simulate(cvode, ConstantForce(), "constant-force", seed=0, out_dir=tmp_path / "me").error is None


def test_pomsrl_simulate_runs_the_scenario_by_its_name(cartpole, tmp_path):
    pomsrl = Path(sys.executable).parent / "pomsrl"
    result = subprocess.run(
        [str(pomsrl), "simulate", "cartpole", "--step-timeout", "0", "--out", str(tmp_path / "run")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert "cartpole:" in result.stdout and "constant controller" in result.stdout
    assert (tmp_path / "run" / "trajectory.csv").is_file()
