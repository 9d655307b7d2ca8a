"""The Jacobi step order, checked against libcosim (an independent FMI master).

libcosim steps every FMU from the values at the start of the step; pomsrl does the same with
``[simulation] order = "jacobi"``. The system: an ego Vehicle, a FrontDriver that changes its
speed at random, an IDM RearDriver reading the ego, and a Sensor reading all three speeds.
"""

from __future__ import annotations

from pathlib import Path

import libcosim_runner
import numpy as np
import pytest

from pomsrl.cosim.errors import ScenarioError
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.scenario import load_scenario
from pomsrl.fmus.build import build_all, fmu_path

STEPS = 200
DT = 0.1
START_VALUES = {
    "ego": {"x0": 0.0, "v0": 12.0, "a_cmd": 0.0},
    "front": {"x0": 40.0, "v0": 12.0, "profile": 2, "t_brake": -1.0, "v_min": 8.0, "v_max": 15.0},
    "rear": {"x0": -30.0, "v0": 14.0, "v_desired": 15.0},
}
CONNECTIONS = [
    ("ego.x", "rear.x_lead"),
    ("ego.v", "rear.v_lead"),
    ("ego.v", "sensor.v_true"),
    ("front.v", "sensor.v_f_true"),
    ("rear.v", "sensor.v_b_true"),
]
RECORDED = ["ego.x", "front.x", "front.v", "rear.x", "rear.v", "sensor.v", "sensor.v_f", "sensor.v_b"]


@pytest.fixture(scope="module", autouse=True)
def built_fmus() -> None:
    build_all()  # incremental: a no-op when the FMUs are up to date


def scenario_file(tmp_path: Path, order: str) -> Path:
    fmus = {"ego": "Vehicle", "front": "FrontDriver", "rear": "RearDriver", "sensor": "Sensor"}
    lines = ["connections = [", *(f'    "{a} -> {b}",' for a, b in CONNECTIONS), "]", ""]
    lines += [f"[simulation]\ndt = {DT}\nstop_time = {STEPS * DT}\norder = {order!r}\n"]
    for name, model in fmus.items():
        values = ", ".join(f"{k} = {v!r}" for k, v in START_VALUES.get(name, {}).items() if k != "a_cmd")
        lines.append(f'[instances.{name}]\nfmu = "{fmu_path(model)}"\nparameters = {{ {values} }}\n')
    lines.append('[actions.acceleration]\nunit = "m/s2"\nrange = [-8.0, 3.0]\nto = "ego.a_cmd"\n')
    lines.append("[signals]\n" + "\n".join(f'{r.replace(".", "_")} = "{r}"' for r in RECORDED))
    path = tmp_path / f"three_cars_{order}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def run_pomsrl(path: Path) -> dict[str, np.ndarray]:
    with CoSimulation(load_scenario(path)) as sim:
        sim.reset()
        rows = np.array([sim.step([0.0]) for _ in range(STEPS)])
    return {name: rows[:, i] for i, name in enumerate(RECORDED)}


def run_libcosim() -> dict[str, np.ndarray]:
    libcosim_runner.quiet()
    fmus = {"ego": "Vehicle", "front": "FrontDriver", "rear": "RearDriver", "sensor": "Sensor"}
    execution = libcosim_runner.build_execution(
        DT, {name: fmu_path(model) for name, model in fmus.items()}, START_VALUES, CONNECTIONS
    )
    return libcosim_runner.record(execution, RECORDED, STEPS)


def largest_difference(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> float:
    return max(float(np.max(np.abs(a[name] - b[name]))) for name in RECORDED)


def test_jacobi_trajectory_equals_libcosim(tmp_path) -> None:
    reference = run_libcosim()
    jacobi = run_pomsrl(scenario_file(tmp_path, "jacobi"))
    gauss_seidel = run_pomsrl(scenario_file(tmp_path, "gauss-seidel"))
    assert np.ptp(reference["front.v"]) > 1.0  # the front car does change its speed
    assert largest_difference(jacobi, reference) < 1e-9  # libcosim's time is in ns: 0.1 s steps differ by 1 ulp
    # Gauss-Seidel is a different (legitimate) scheme: the rear car sees the ego one step earlier
    assert largest_difference(gauss_seidel, reference) > 1e-3


def test_jacobi_feeds_every_instance_the_values_at_the_start_of_the_step(tmp_path) -> None:
    with CoSimulation(load_scenario(scenario_file(tmp_path, "jacobi"))) as jacobi:
        jacobi.reset()
        x0 = jacobi.read("ego.x")
        jacobi.step([3.0])
        assert jacobi.read("rear.x_lead") == x0  # set before ego stepped
    with CoSimulation(load_scenario(scenario_file(tmp_path, "gauss-seidel"))) as gauss_seidel:
        gauss_seidel.reset()
        gauss_seidel.step([3.0])
        assert gauss_seidel.read("rear.x_lead") == gauss_seidel.read("ego.x") != x0  # set after ego stepped


def test_an_unknown_order_is_refused_with_the_choices(tmp_path) -> None:
    path = scenario_file(tmp_path, "parallel")
    with pytest.raises(
        ScenarioError,
        match=r"\[simulation\]: order 'parallel' is not a step order; choose one of 'gauss-seidel', 'jacobi'",
    ):
        load_scenario(path)
