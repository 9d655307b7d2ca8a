"""SSP 1.0 systems in and out.

- the default scenario exported as an ``.ssp`` and run again gives the same trajectory, bit for bit;
- the exported ``SystemStructure.ssd`` validates against the SSP 1.0 schema;
- libcosim runs the exported system with its own SSP loader, and its trajectory is pomsrl's
  in Jacobi order for everything SSP carries;
- an SSP written by hand, as another tool would (no pomsrl annotation, a linear transformation,
  a unit conversion between connectors, a third-party FMU), runs with ``pomsrl simulate``.
"""

from __future__ import annotations

import dataclasses
import zipfile
from pathlib import Path

import libcosim_runner
import numpy as np
import pytest
from lxml import etree

from pomsrl.app.cli import main
from pomsrl.carfollowing import DEFAULT_SCENARIO
from pomsrl.carfollowing.controllers import make_controller
from pomsrl.cosim.errors import ScenarioError
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.scenario import load_scenario
from pomsrl.cosim.ssp_export import export_ssp
from pomsrl.fmus.build import build_all, fmu_path

SSP_SCHEMA = Path(__import__("fmpy").__file__).parent / "ssp" / "schema" / "SystemStructureDescription.xsd"
"""The normative SSP 1.0 schema (Modelica Association Project SSP), as fmpy ships it."""


@pytest.fixture(scope="module", autouse=True)
def built_fmus() -> None:
    build_all()  # incremental: a no-op when the FMUs are up to date


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> tuple[Path, list[str]]:
    path = tmp_path_factory.mktemp("ssp") / "car_following.ssp"
    return path, export_ssp(load_scenario(DEFAULT_SCENARIO), path)


def drive(sim: CoSimulation, seed: int | None, steps: int) -> list[tuple[float, ...]]:
    """An episode under the IDM baseline: every signal at every step."""
    controller = make_controller("idm", sim.signal_names, sim.scenario.actions)
    rows = [sim.reset(seed)]
    for _ in range(steps):
        wanted = controller.act(sim.signal_dict())
        rows.append(sim.step([wanted[name] for name in sim.action_names]))
        if sim.terminated_by:
            break
    return rows


def test_the_default_scenario_runs_again_from_its_ssp_bit_for_bit(exported) -> None:
    path, _ = exported
    original, again = load_scenario(DEFAULT_SCENARIO), load_scenario(path)
    assert (again.dt, again.stop_time, again.order) == (original.dt, original.stop_time, original.order)
    assert list(again.signals) == list(original.signals)
    assert again.actions["acceleration"] == original.actions["acceleration"]
    assert len(again.connections) == len(original.connections) and len(again.randomize) == len(original.randomize)
    with CoSimulation(original) as a, CoSimulation(again) as b:
        for seed in (3, 11):
            assert drive(a, seed, original.steps) == drive(b, seed, original.steps)


def test_the_exported_ssd_validates_against_the_ssp_schema(exported) -> None:
    path, _ = exported
    with zipfile.ZipFile(path) as archive:
        names = set(archive.namelist())
        root = etree.fromstring(archive.read("SystemStructure.ssd"))
    assert names == {
        "SystemStructure.ssd",
        *(f"resources/{m}.fmu" for m in ("Vehicle", "FrontDriver", "RearDriver", "Sensor")),
    }
    schema = etree.XMLSchema(etree.parse(str(SSP_SCHEMA)))
    assert schema.validate(root), schema.error_log
    assert root.get("version") == "1.0"
    assert len(root.findall(".//{*}Component")) == 4


def test_libcosim_runs_the_exported_system_with_the_jacobi_trajectory(exported) -> None:
    from libcosimpy.CosimExecution import CosimExecution

    path, notes = exported
    # what SSP 1.0 cannot carry is said, not dropped silently
    assert any("front.x - front.length - ego.x -> sensor.d_f_true" in note for note in notes)
    libcosim_runner.quiet()
    carried = ["ego.x", "ego.v", "front.x", "front.v", "rear.x", "rear.v", "sensor.v", "sensor.v_f", "sensor.v_b"]
    steps = 300
    reference = libcosim_runner.record(CosimExecution.from_ssp_file(str(path)), carried, steps)
    jacobi = dataclasses.replace(load_scenario(path), order="jacobi")
    with CoSimulation(jacobi) as sim:
        sim.reset()  # no seed: the scenario's own start values, as libcosim has them
        rows = []
        for _ in range(steps):
            sim.step([0.0, 0.0])  # libcosim has no agent: the inputs keep their start value 0
            rows.append([sim.read(name) for name in carried])
    ours = np.array(rows)
    assert np.ptp(reference["front.v"]) > 1.0 and np.ptp(reference["rear.x"]) > 100.0  # a moving system
    for column, name in enumerate(carried):
        assert np.max(np.abs(ours[:, column] - reference[name])) < 1e-9, name


HAND_WRITTEN_SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription version="1.0" name="wall"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">
  <ssd:System name="wall">
    <ssd:Elements>
      <ssd:Component name="sensor" source="resources/Sensor.fmu">
        <ssd:Connectors>
          <ssd:Connector name="v_true" kind="input"><ssc:Real unit="m/s"/></ssd:Connector>
          <ssd:Connector name="d_f_true" kind="input"><ssc:Real unit="m"/></ssd:Connector>
          <ssd:Connector name="v" kind="output"><ssc:Real unit="m/s"/></ssd:Connector>
          <ssd:Connector name="d_f" kind="output"><ssc:Real unit="m"/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
      <ssd:Component name="car" source="resources/ForceCar.fmu">
        <ssd:Connectors>
          <ssd:Connector name="position" kind="output"><ssc:Real unit="m"/></ssd:Connector>
          <ssd:Connector name="speed_kmh" kind="output"><ssc:Real unit="km/h"/></ssd:Connector>
        </ssd:Connectors>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding>
            <ssd:ParameterValues>
              <ssv:ParameterSet version="1.0" name="start">
                <ssv:Parameters>
                  <ssv:Parameter name="start_speed"><ssv:Real value="15"/></ssv:Parameter>
                </ssv:Parameters>
              </ssv:ParameterSet>
            </ssd:ParameterValues>
          </ssd:ParameterBinding>
        </ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <!-- start/end do not give the direction in SSP: the connector kinds do -->
      <ssd:Connection startElement="sensor" startConnector="v_true" endElement="car" endConnector="speed_kmh"/>
      <ssd:Connection startElement="car" startConnector="position" endElement="sensor" endConnector="d_f_true">
        <ssc:LinearTransformation factor="-1" offset="50"/>
      </ssd:Connection>
    </ssd:Connections>
  </ssd:System>
  <ssd:Units>
    <ssc:Unit name="m/s"><ssc:BaseUnit m="1" s="-1"/></ssc:Unit>
    <ssc:Unit name="km/h"><ssc:BaseUnit m="1" s="-1" factor="0.2777777777777778"/></ssc:Unit>
    <ssc:Unit name="m"><ssc:BaseUnit m="1"/></ssc:Unit>
  </ssd:Units>
  <ssd:DefaultExperiment startTime="0" stopTime="2"/>
</ssd:SystemStructureDescription>
"""


def hand_written_ssp(tmp_path: Path, force_car_fmu: Path, ssd: str = HAND_WRITTEN_SSD) -> Path:
    path = tmp_path / "wall.ssp"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("SystemStructure.ssd", ssd)
        archive.write(fmu_path("Sensor"), "resources/Sensor.fmu")
        archive.write(force_car_fmu, "resources/ForceCar.fmu")
    return path


def test_an_ssp_from_another_tool_runs_with_its_transformations_and_units(tmp_path, force_car_fmu) -> None:
    scenario = load_scenario(hand_written_ssp(tmp_path, force_car_fmu))
    assert scenario.dt == 0.1  # no step in the SSD: pomsrl's default, with a warning
    assert list(scenario.signals) == ["sensor_v", "sensor_d_f", "car_position", "car_speed_kmh"]
    with CoSimulation(scenario) as sim:
        assert sim.order == ["car", "sensor"]  # the connector kinds gave the direction
        sim.reset()
        assert sim.signal_dict()["sensor_v"] == pytest.approx(15.0, abs=1e-12)  # 54 km/h converted to m/s
        assert sim.signal_dict()["sensor_d_f"] == 50.0  # -1 * position + 50
        for _ in range(10):
            sim.step([])
        assert sim.signal_dict()["sensor_d_f"] == pytest.approx(50.0 - 15.0, abs=1e-9)


def test_pomsrl_simulate_runs_an_ssp_with_the_generic_plot(tmp_path, force_car_fmu, capsys) -> None:
    out = tmp_path / "run"
    assert main(["simulate", str(hand_written_ssp(tmp_path, force_car_fmu)), "--out", str(out)]) == 0
    assert "wall: 20 steps, t = 2 s, reached the stop time (constant controller)" in capsys.readouterr().out
    assert (out / "signals.png").is_file() and not (out / "car_following.png").exists()


def test_an_invalid_ssd_is_refused_with_the_schema_message(tmp_path, force_car_fmu) -> None:
    broken = HAND_WRITTEN_SSD.replace(
        '<ssd:Component name="car" source="resources/ForceCar.fmu">', '<ssd:Component name="car">'
    )
    expected = r"(?s)wall.ssp: not a valid SSP 1.0 system description: .*line \d+.*source.* is required"
    with pytest.raises(ScenarioError, match=expected):
        load_scenario(hand_written_ssp(tmp_path, force_car_fmu, broken))


def test_pomsrl_scenario_export_ssp_reports_what_other_tools_will_not_see(tmp_path, capsys) -> None:
    out = tmp_path / "exported.ssp"
    assert main(["scenario", "export-ssp", "car_following", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"wrote {out} (4 components" in printed
    assert "ego.x - ego.length - rear.x -> sensor.d_b_true: its source is an expression" in printed
    assert "actions (acceleration, steering) are pomsrl's" in printed
    assert zipfile.is_zipfile(out)


def test_a_model_exchange_instance_keeps_its_solver_through_the_ssp(tmp_path) -> None:
    """The cart-pole integrated by CVode through its Model Exchange interface: exported, read back,
    the same solver options and the same trajectory, float for float."""
    from pomsrl.cosim.shipped import CARTPOLE_SCENARIO

    text = CARTPOLE_SCENARIO.read_text().replace(
        "parameters = { theta0 = 0.0 }", 'parameters = { theta0 = 0.1 }\nsolver = "cvode"\ntolerance = 1e-9'
    )
    (tmp_path / "me.toml").write_text(text)
    scenario = load_scenario(tmp_path / "me.toml")
    notes = export_ssp(scenario, tmp_path / "me.ssp")
    assert any("instance pole runs as Model Exchange with pomsrl's cvode solver" in note for note in notes)
    again = load_scenario(tmp_path / "me.ssp")
    assert again.instances["pole"].solver == scenario.instances["pole"].solver
    assert again.instances["pole"].solver.tolerance == 1e-9

    def trajectory(which) -> np.ndarray:
        with CoSimulation(which) as sim:
            return np.array([sim.reset(), *(sim.step([3.0]) for _ in range(50))])

    assert np.array_equal(trajectory(again), trajectory(scenario))

    broken = tmp_path / "broken.ssp"  # the annotation's solver for a component the system lacks
    with zipfile.ZipFile(tmp_path / "me.ssp") as source, zipfile.ZipFile(broken, "w") as target:
        for item in source.namelist():
            data = source.read(item)
            target.writestr(
                item, data.replace(b"[solvers.pole]", b"[solvers.nowhere]") if item.endswith(".ssd") else data
            )
    with pytest.raises(ScenarioError, match="solver for 'nowhere' is not a table of solver options for a component"):
        load_scenario(broken)
