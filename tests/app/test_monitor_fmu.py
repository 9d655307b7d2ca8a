"""Issue 14: the pSTL monitor exported as an FMU (FMI 2.0 and 3.0 CS), checked in three masters.

Every equality here is exact (``np.array_equal``): the FMU runs the monitor's own kernel on the
lowered program, so it must reproduce :func:`pomsrl.monitor.evaluate` float for float.
"""

from __future__ import annotations

import tomllib
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
import tomli_w
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from pomsrl import __version__
from pomsrl.app.cli import main
from pomsrl.app.monitor_fmu import ExportConfig, export_monitor_fmu
from pomsrl.carfollowing.defaults import DEFAULT_SPEC, scenario_file
from pomsrl.carfollowing.safety import SafeDistanceParams, safe_distance_signals
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.scenario import load_scenario
from pomsrl.fmus import build_all, fmu_path
from pomsrl.monitor import DerivedSignal, OnlineMonitor, evaluate, expression_signal
from pomsrl.monitor.errors import ExportError, SpecError
from pomsrl.monitor.fmu import MonitorFmuConfig, name_problem, write_model

DT = 0.1
MIXED = "historically[0, 0.5]((d_f > d_f_safe) and once[0, 0.3](d_b > 2)) or (prev x > 1 since[0.1, 0.4] x < 0)"
MIXED_DERIVED = ("d_f_safe = 1.0*v + v^2/16",)
MIXED_INPUTS = ("d_b", "d_f", "v", "x")


@pytest.fixture(scope="module")
def mixed(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    """since, prev, an inlined expression, all subformula outputs, doStep multiples up to 2."""
    out = tmp_path_factory.mktemp("mixed") / "Mixed.fmu"
    config = ExportConfig(MIXED, DT, out, derived=MIXED_DERIVED, units={"d_f": "m", "v": "m/s"}, outputs="all")
    config = ExportConfig(**{**config.__dict__, "max_multiple": 2})
    return {b.fmi_version: b.path for b in export_monitor_fmu(config).builds}


@pytest.fixture(scope="module")
def scenario_variant(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped car-following scenario with sensor noise, as a file the tests may change."""
    raw = tomllib.loads(scenario_file("car_following").read_text())
    raw["instances"]["sensor"]["parameters"].update(eps_v=0.2, eps_d=0.3)
    path = tmp_path_factory.mktemp("scenario") / "noisy.toml"
    path.write_text(tomli_w.dumps(raw))
    return path


@pytest.fixture(scope="module")
def safety(tmp_path_factory: pytest.TempPathFactory, scenario_variant: Path) -> dict[int, Path]:
    """The default spec with the CasADi safe distances as C, limits from the noisy scenario."""
    out = tmp_path_factory.mktemp("safety") / "Monitor.fmu"
    units = {"d_f": "m", "d_b": "m", "v": "m/s", "v_f": "m/s", "v_b": "m/s", "lat_offset": "m"}
    config = ExportConfig(DEFAULT_SPEC, DT, out, safe_distances="derived", scenario=str(scenario_variant), units=units)
    return {b.fmi_version: b.path for b in export_monitor_fmu(config).builds}


def _trace(n: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {name: np.cumsum(rng.normal(size=n)) for name in MIXED_INPUTS}


def _input_table(trace: dict[str, np.ndarray]) -> np.ndarray:
    names = sorted(trace)
    n = len(trace[names[0]])
    dtype = [("time", np.float64)] + [(name, np.float64) for name in names]
    return np.array(list(zip(np.arange(n) * DT, *(trace[name] for name in names))), dtype=dtype)


# --- the model description -----------------------------------------------------------------


@pytest.mark.parametrize("version", [2, 3])
def test_fmpy_validation_finds_no_problems(safety, mixed, version):
    assert validate_fmu(str(safety[version])) == []
    assert validate_fmu(str(mixed[version])) == []


@pytest.mark.parametrize("version", [2, 3])
def test_description_carries_formula_horizon_version_units_and_parameters(safety, scenario_variant, version):
    md = read_model_description(str(safety[version]))
    variables = {v.name: v for v in md.modelVariables}
    assert DEFAULT_SPEC.strip() in md.description and "horizon 4 s = 40 steps" in md.description
    assert md.generationTool.startswith(f"pomsrl {__version__}")
    assert md.coSimulation.canHandleVariableCommunicationStepSize is False
    assert md.defaultExperiment.stepSize == str(DT) or float(md.defaultExperiment.stepSize) == DT
    for name in ("d_f", "d_b", "v", "v_f", "v_b"):
        assert variables[name].causality == "input"
    assert variables["d_f"].unit == "m" and variables["v_b"].unit == "m/s"
    assert variables["rho"].causality == "output" and variables["rho"].type in ("Real", "Float64")
    assert variables["sat"].type == "Boolean"
    params = SafeDistanceParams.from_scenario(load_scenario(scenario_variant))
    assert float(variables["eps_v"].start) == params.eps_v == 0.2
    assert float(variables["eps_d"].start) == 0.3 and variables["eps_d"].unit == "m"
    assert float(variables["b_ego_min"].start) == params.b_ego_min
    with zipfile.ZipFile(safety[version]) as archive:
        root = ET.fromstring(archive.read("modelDescription.xml"))
    path = (
        "VendorAnnotations/Tool[@name='pomsrl']/pSTLMonitor" if version == 2 else "Annotations/Annotation/pSTLMonitor"
    )
    annotation = root.find(path)
    assert annotation is not None
    assert annotation.get("formula") == DEFAULT_SPEC
    assert annotation.get("horizon") == "4" and annotation.get("horizon_steps") == "40"
    assert annotation.get("pomsrl_version") == __version__


# --- master 1: fmpy.simulate_fmu with an input table -----------------------------------------


@pytest.mark.parametrize("version", [2, 3])
def test_simulate_fmu_equals_evaluate_float_for_float(mixed, version):
    trace = _trace(300, seed=version)
    calls: list[str] = []
    result = simulate_fmu(
        str(mixed[version]),
        stop_time=300 * DT,
        output_interval=DT,
        input=_input_table(trace),
        output=["rho", "sat", "rho_9"],
        validate=True,
        fmi_call_logger=calls.append,
    )
    derived = [expression_signal(t) for t in MIXED_DERIVED]
    reference = evaluate(MIXED, trace, DT, derived=derived)
    # doStep(t_k) takes the inputs at t_k as the sample: the output at t_k+1 is rho(t_k), and
    # the initial output previews rho(t_0).
    assert len(result) == 301
    assert np.array_equal(result["rho"][1:], reference)
    assert result["rho"][0] == reference[0]
    assert np.array_equal(result["sat"][1:], reference >= 0)
    since = "((prev (x > 1.0)) since[0.1, 0.4] (x < 0.0))"
    assert np.array_equal(result["rho_9"][1:], evaluate(since, trace, DT))
    steps = [c for c in calls if "DoStep" in c]
    assert len(steps) == 300 and all(c.endswith("-> OK") for c in steps)
    assert not [c for c in calls if c.endswith(("-> Warning", "-> Discard", "-> Error", "-> Fatal"))]


# --- the FMU driven call by call (errors, inf, multiples, reset) ---------------------------


class Driven:
    """One instance of an exported monitor through fmpy's thin wrappers, logging into ``messages``."""

    def __init__(self, path: Path, unzip: Path, **start: float | bool) -> None:
        md = read_model_description(str(path))
        self.version = md.fmiMajorVersion
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.messages: list[str] = []
        kwargs = dict(
            guid=md.guid or md.instantiationToken,
            unzipDirectory=extract(str(path), str(unzip)),
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName="monitor",
        )
        if self.version == 2:
            from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
            from fmpy.fmi2 import defaultCallbacks as default

            # Our own callbacks, kept alive here: fmpy's default logger goes through a process-wide
            # native proxy that other FMU users in the same process re-point (and may free).
            self._callbacks = fmi2CallbackFunctions()
            self._callbacks.logger = fmi2CallbackLoggerTYPE(
                lambda env, name, status, category, message: self.messages.append(message.decode())
            )
            self._callbacks.allocateMemory = default.allocateMemory
            self._callbacks.freeMemory = default.freeMemory
            self.fmu = FMU2Slave(**kwargs)
            self.fmu.instantiate(callbacks=self._callbacks)
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        else:
            from fmpy.fmi3 import FMU3Slave

            self.fmu = FMU3Slave(**kwargs)
            self.fmu.instantiate(logMessage=lambda env, status, cat, msg: self.messages.append(msg.decode()))
            self.fmu.enterInitializationMode(startTime=0.0)
        for name, value in start.items():
            if isinstance(value, bool):
                setter = self.fmu.setBoolean
            else:
                setter = self.fmu.setReal if self.version == 2 else self.fmu.setFloat64
            setter([self.vr[name]], [value])
        self.fmu.exitInitializationMode()
        self.time = 0.0

    def set(self, sample: dict[str, float]) -> None:
        setter = self.fmu.setReal if self.version == 2 else self.fmu.setFloat64
        setter([self.vr[n] for n in sample], list(sample.values()))

    def step(self, h: float = DT) -> None:
        self.fmu.doStep(self.time, h)
        self.time += h

    def rho(self) -> float:
        getter = self.fmu.getReal if self.version == 2 else self.fmu.getFloat64
        return getter([self.vr["rho"]])[0]


@pytest.fixture
def driven(tmp_path: Path):
    opened: list[Driven] = []

    def factory(path: Path, **start: float | bool) -> Driven:
        fmu = Driven(path, tmp_path / f"unzip{len(opened)}", **start)
        opened.append(fmu)
        return fmu

    yield factory
    for fmu in opened:
        fmu.fmu.freeInstance()


def _messages(fmu: Driven) -> str:
    return "\n".join(fmu.messages)


@pytest.mark.parametrize("version", [2, 3])
def test_wrong_step_size_is_an_error_naming_both_steps(mixed, driven, version):
    from fmpy.fmi1 import FMICallException

    fmu = driven(mixed[version])
    fmu.set({"d_b": 1.0, "d_f": 1.0, "v": 1.0, "x": 1.0})
    with pytest.raises(FMICallException) as caught:
        fmu.step(0.05)
    assert caught.value.status == 3  # Error
    text = _messages(fmu)
    assert "communication step size 0.050000000000000003 s" in text and "dt = 0.10000000000000001 s" in text
    assert "k = 2..2" in text


@pytest.mark.parametrize("version", [2, 3])
def test_nan_input_is_an_error_naming_the_signal(mixed, driven, version):
    from fmpy.fmi1 import FMICallException

    fmu = driven(mixed[version])
    fmu.set({"d_b": 1.0, "d_f": float("nan"), "v": 1.0, "x": 1.0})
    with pytest.raises(FMICallException) as caught:
        fmu.step()
    assert caught.value.status == 3
    assert 'input "d_f" is NaN' in _messages(fmu)


def test_atom_that_evaluates_to_nan_is_named(mixed, driven):
    from fmpy.fmi1 import FMICallException

    fmu = driven(mixed[2])
    fmu.set({"d_b": 1.0, "d_f": float("inf"), "v": float("inf"), "x": 1.0})  # inf - inf
    with pytest.raises(FMICallException):
        fmu.step()
    assert "atom (d_f > d_f_safe) evaluates to NaN" in _messages(fmu)


@pytest.mark.parametrize("version", [2, 3])
def test_infinite_inputs_multiples_and_reset_follow_the_online_monitor(mixed, driven, version):
    trace = _trace(60, seed=7)
    trace["d_b"][10:14] = np.inf  # no car behind: allowed, as in the online monitor
    trace["x"][20] = -np.inf
    online = OnlineMonitor(MIXED, DT, derived=[expression_signal(t) for t in MIXED_DERIVED])
    fmu = driven(mixed[version])
    expected, got = [], []
    for k in range(60):
        sample = {name: float(trace[name][k]) for name in MIXED_INPUTS}
        fmu.set(sample)
        if k % 3 == 2:  # h = 2 dt: two samples with the inputs held
            online.update(sample)
            fmu.step(2 * DT)
        else:
            fmu.step()
        expected.append(online.update(sample))
        got.append(fmu.rho())
    assert np.array_equal(got, expected)
    fmu.fmu.reset()
    if fmu.version == 2:
        fmu.fmu.setupExperiment(startTime=0.0)
        fmu.fmu.enterInitializationMode()
    else:
        fmu.fmu.enterInitializationMode(startTime=0.0)
    fmu.fmu.exitInitializationMode()
    fmu.time = 0.0
    online.reset()
    first = {name: float(trace[name][0]) for name in MIXED_INPUTS}
    fmu.set(first)
    fmu.step()
    assert fmu.rho() == online.update(first)


# --- master 2: pomsrl's own co-simulation master --------------------------------------------


def test_pomsrl_master_runs_the_fmu_next_to_the_online_monitor(safety, scenario_variant, tmp_path):
    raw = tomllib.loads(scenario_variant.read_text())
    raw["instances"]["monitor"] = {"fmu": str(safety[2]), "parameters": {"inputs_at_step_end": True}}
    raw["connections"] += [f"sensor.{n} -> monitor.{n}" for n in ("d_f", "d_b", "v", "v_f", "v_b")]
    raw["connections"].append("ego.lat_offset -> monitor.lat_offset")
    raw["signals"]["rho_fmu"] = "monitor.rho"
    path = tmp_path / "with_monitor.toml"
    path.write_text(tomli_w.dumps(raw))
    scenario = load_scenario(path)
    params = SafeDistanceParams.from_scenario(scenario)
    online = OnlineMonitor(DEFAULT_SPEC, scenario.dt, derived=safe_distance_signals(params))
    index = list(scenario.signals).index("rho_fmu")
    rng = np.random.default_rng(0)
    fmu_rho, online_rho = [], []
    with CoSimulation(scenario) as sim:
        for seed in (1, 2):
            signals = sim.reset(seed=seed)
            online.reset()
            for step in range(250):
                named = dict(zip(sim.signal_names, signals))
                online_rho.append(online.update(named))
                fmu_rho.append(signals[index])
                if sim.terminated_by or step == 249:
                    break
                signals = sim.step([rng.uniform(-1.0, 0.6), 0.0])
    assert len(fmu_rho) > 200
    assert np.array_equal(fmu_rho, online_rho)
    assert min(online_rho) < 0 < max(online_rho)  # both verdicts occur, so the check has teeth


# --- master 3: libcosim (Open Simulation Platform) with our Vehicle FMUs ---------------------


def test_libcosim_with_vehicle_fmus_equals_evaluate(tmp_path):
    cosim = pytest.importorskip("libcosimpy.CosimExecution")
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    spec = "historically[0, 1]((x_f - 4.5 - x > d_f_safe) and once[0, 0.5](v_f > 11))"
    monitor = export_monitor_fmu(ExportConfig(spec, DT, tmp_path / "Gap.fmu", derived=["d_f_safe"], fmi_versions=(2,)))
    build_all()
    execution = cosim.CosimExecution.from_step_size(step_size=int(DT * 1e9))
    ego = execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmu_path("Vehicle")), instance_name="ego"))
    front = execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmu_path("FrontDriver")), instance_name="front"))
    mon = execution.add_local_slave(CosimLocalSlave(fmu_path=str(monitor.builds[0].path), instance_name="monitor"))
    refs = {i: {v.name.decode(): v.reference for v in execution.slave_variables(i)} for i in (ego, front, mon)}
    for source, variable, target in [(ego, "x", "x"), (ego, "v", "v"), (front, "x", "x_f"), (front, "v", "v_f")]:
        execution.connect_real_variables(source, refs[source][variable], mon, refs[mon][target])
    execution.real_initial_value(ego, refs[ego]["v0"], 14.0)
    execution.real_initial_value(ego, refs[ego]["a_cmd"], 0.5)
    for name, value in {"x0": 30.0, "v0": 12.0, "t_change": 1.0}.items():
        execution.real_initial_value(front, refs[front][name], value)
    execution.integer_initial_value(front, refs[front]["profile"], 1)
    execution.integer_initial_value(front, refs[front]["seed"], 3)
    observer = CosimObserver.create_time_series()
    execution.add_observer(observer)
    watched = {"x": (ego, "x"), "v": (ego, "v"), "x_f": (front, "x"), "v_f": (front, "v"), "rho": (mon, "rho")}
    for slave, variable in watched.values():
        observer.start_time_series(slave, refs[slave][variable], CosimVariableType.REAL)
    n = 120
    assert execution.simulate_until(target_time=int(n * DT * 1e9))
    series = {}
    for name, (slave, variable) in watched.items():
        times, steps, values = observer.time_series_real_samples(slave, refs[slave][variable], 0, sample_count=n + 1)
        assert list(steps) == list(range(len(steps))) and times[1] == int(DT * 1e9)  # from t = 0, every step
        series[name] = np.array(values)
    params = SafeDistanceParams.from_scenario(load_scenario(scenario_file("car_following")))
    reference = evaluate(spec, {k: series[k] for k in ("x", "v", "x_f", "v_f")}, DT, safe_distance_signals(params))
    # libcosim feeds each step the values at its start: the output at t_k+1 is rho(t_k).
    assert len(series["rho"]) >= 100 and len({len(v) for v in series.values()}) == 1
    assert np.array_equal(series["rho"][1:], reference[:-1])
    assert min(reference) < 0 < max(reference)


# --- bad input ---------------------------------------------------------------------------------


def test_formula_error_at_export_shows_the_caret(tmp_path, capsys):
    status = main(
        ["spec", "export-fmu", "historically[0, 2](d_f >> 3)", "--dt", "0.1", "--out", str(tmp_path / "M.fmu")]
    )
    err = capsys.readouterr().err
    assert status == 1
    assert "1:" in err and "^" in err
    assert not (tmp_path / "M.fmu").exists()


def test_bound_that_is_not_a_multiple_of_dt_is_refused_with_a_caret(tmp_path):
    with pytest.raises(SpecError, match="not a multiple of dt") as caught:
        write_model(MonitorFmuConfig("once[0, 0.25](a > 0)", 0.1), tmp_path)
    assert "^" in str(caught.value)


@pytest.mark.parametrize(
    "formula, expected",
    [
        ("double > 0", "C keyword"),
        ("time > 0", "independent variable"),
        ("rho > 0", "clashes with the FMU's output"),
        ("__x > 0", "reserves names starting with '__'"),
    ],
)
def test_signal_name_that_cannot_be_an_fmi_variable_is_refused_with_its_rule(tmp_path, formula, expected):
    with pytest.raises(ExportError, match=expected) as caught:
        write_model(MonitorFmuConfig(formula, 0.1), tmp_path)
    assert repr(formula.split()[0]) in str(caught.value)


def test_name_rules_follow_the_structured_naming_convention():
    assert name_problem("d_f") is None
    assert "'.' is not allowed" in name_problem("ego.v")
    assert "'[' is not allowed" in name_problem("v[1]")
    assert "starts with a letter" in name_problem("1v")


def test_bad_model_name_python_function_and_unit_are_refused(tmp_path):
    with pytest.raises(ExportError, match="modelIdentifier"):
        write_model(MonitorFmuConfig("a > 0", 0.1, name="My Monitor"), tmp_path)
    python = DerivedSignal("b", ("a",), lambda a: a)
    with pytest.raises(ExportError, match="Python function, which cannot run inside an FMU"):
        write_model(MonitorFmuConfig("b > 0", 0.1, derived=[python]), tmp_path)
    with pytest.raises(ExportError, match="does not read as an input"):
        write_model(MonitorFmuConfig("a > 0", 0.1, units={"z": "m"}), tmp_path)


def test_cli_exports_both_versions_and_is_incremental(tmp_path, capsys):
    args = ["spec", "export-fmu", "once[0, 1](speed > 3)", "--dt", "0.1", "--unit", "speed=km/h"]
    args += ["--outputs", "all", "--out", str(tmp_path / "Speed.fmu")]
    assert main(args) == 0
    first = capsys.readouterr().out
    assert "built  FMI 2.0" in first and "built  FMI 3.0" in first and "speed [km/h]" in first
    assert (tmp_path / "Speed.fmu").is_file() and (tmp_path / "fmi3" / "Speed.fmu").is_file()
    assert main(args) == 0
    assert capsys.readouterr().out.count("up-to-date") == 2
    assert validate_fmu(str(tmp_path / "fmi3" / "Speed.fmu")) == []


def test_fmu_without_units_derived_signals_or_inputs_validates_and_runs(tmp_path):
    builds = export_monitor_fmu(ExportConfig("historically[0, 0.3](a > b)", DT, tmp_path / "Plain.fmu")).builds
    assert [validate_fmu(str(b.path)) for b in builds] == [[], []]
    constant = export_monitor_fmu(ExportConfig("1 > 0", DT, tmp_path / "Const.fmu", fmi_versions=(2,))).builds[0]
    assert list(simulate_fmu(str(constant.path), stop_time=0.3, output=["rho"])["rho"]) == [1.0] * 4


@pytest.mark.parametrize("variant", ["derived", "paper"])
def test_casadi_safe_distances_in_c_equal_the_online_ones(tmp_path, scenario_variant, driven, variant):
    spec = "(d_f > d_f_safe) and (d_b > d_b_safe)"  # no window: every sample compares the distances
    config = ExportConfig(
        spec, DT, tmp_path / "Gaps.fmu", safe_distances=variant, scenario=str(scenario_variant), fmi_versions=(2,)
    )
    fmu = driven(export_monitor_fmu(config).builds[0].path)
    params = SafeDistanceParams.from_scenario(load_scenario(scenario_variant))
    online = OnlineMonitor(spec, DT, derived=safe_distance_signals(params, variant))
    rng = np.random.default_rng(5)
    got, expected = [], []
    for _ in range(400):
        sample = dict(zip(("d_b", "d_f", "v", "v_b", "v_f"), rng.uniform([0, 0, 0, 0, 0], [60, 60, 20, 20, 20])))
        fmu.set(sample)
        fmu.step()
        got.append(fmu.rho())
        expected.append(online.update(sample))
    assert np.array_equal(got, expected)
    assert min(expected) < 0 < max(expected)


def test_fmu_state_restores_the_windows(mixed, driven):
    fmu = driven(mixed[2])
    trace = _trace(40, seed=11)
    rows = [{name: float(trace[name][k]) for name in MIXED_INPUTS} for k in range(40)]
    for row in rows[:20]:
        fmu.set(row)
        fmu.step()
    state = fmu.fmu.getFMUstate()
    first = []
    for row in rows[20:]:
        fmu.set(row)
        fmu.step()
        first.append(fmu.rho())
    fmu.fmu.setFMUstate(state)
    fmu.time = 20 * DT
    again = []
    for row in rows[20:]:
        fmu.set(row)
        fmu.step()
        again.append(fmu.rho())
    fmu.fmu.freeFMUstate(state)
    assert again == first and len(set(first)) > 3
