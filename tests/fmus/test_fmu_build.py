"""The FMU builder: outputs, fmpy validation and simulation, incremental rebuilds, build errors."""

from __future__ import annotations

import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from pomsrl.app.cli import main
from pomsrl.errors import PomsrlError
from pomsrl.fmus.build import SOURCE_DIR, build_all, build_model, fmu_path
from pomsrl.fmus.errors import FMUBuildError
from pomsrl.fmus.model_spec import load_model_spec
from pomsrl.paths import fmu_dir

EXPECTED = {
    ("CartPole", 2),
    ("CartPole", 3),
    ("FrontDriver", 2),
    ("RearDriver", 2),
    ("Sensor", 2),
    ("Vehicle", 2),
    ("Vehicle", 3),
}
SRC = SOURCE_DIR


def test_build_produces_the_documented_files(built):
    assert set(built) == EXPECTED
    for (name, version), result in built.items():
        assert result.path == fmu_path(name, version)
        assert result.path.parent == (fmu_dir() if version == 2 else fmu_dir() / "fmi3")
        platform = "linux64" if version == 2 else "x86_64-linux"
        with zipfile.ZipFile(result.path) as archive:
            assert sorted(archive.namelist()) == sorted(["modelDescription.xml", f"binaries/{platform}/{name}.so"])


def test_second_build_is_up_to_date(built):
    assert {r.status for r in build_all()} == {"up-to-date"}


@pytest.mark.parametrize("key", sorted(EXPECTED))
def test_fmpy_validation_finds_no_problems(built, key):
    assert validate_fmu(str(built[key].path)) == []


@pytest.mark.parametrize("key", sorted(EXPECTED))
def test_each_fmu_runs_alone_under_simulate_fmu(built, key):
    result = simulate_fmu(str(built[key].path), stop_time=2.0, output_interval=0.1)
    md = read_model_description(str(built[key].path))
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    assert list(result.dtype.names) == ["time", *outputs]
    assert result["time"][-1] == pytest.approx(2.0)
    assert all(np.all(np.isfinite(result[name])) for name in outputs)


def test_model_description_declares_the_capabilities(built):
    md2 = read_model_description(str(built[("Vehicle", 2)].path))
    md3 = read_model_description(str(built[("Vehicle", 3)].path))
    for md in (md2, md3):
        assert md.coSimulation.canHandleVariableCommunicationStepSize
        assert md.coSimulation.canGetAndSetFMUstate
    assert [(v.name, v.valueReference) for v in md2.modelVariables] == [
        (v.name, v.valueReference) for v in md3.modelVariables if v.name != "time"
    ]
    assert {v.type for v in md3.modelVariables} == {"Float64"}
    front = read_model_description(str(built[("FrontDriver", 2)].path))
    assert {v.name: v.type for v in front.modelVariables}["seed"] == "Integer"


def test_token_is_a_content_hash_per_version(built):
    guid2 = read_model_description(str(built[("Vehicle", 2)].path)).guid
    token3 = read_model_description(str(built[("Vehicle", 3)].path)).instantiationToken
    assert guid2.startswith("{") and len(guid2) == 38 and guid2 != token3


def _copy_sources(tmp_path: Path, models: tuple[str, ...]) -> Path:
    src = tmp_path / "fmus"
    shutil.copytree(SRC / "framework", src / "framework")
    for model in models:
        shutil.copytree(SRC / model, src / model)
    return src


def test_force_and_source_change_rebuild(tmp_path):
    src = _copy_sources(tmp_path, ("Sensor",))
    out = tmp_path / "out"
    assert [r.status for r in build_all(src, out)] == ["built"]
    assert [r.status for r in build_all(src, out)] == ["up-to-date"]
    assert [r.status for r in build_all(src, out, force=True)] == ["built"]
    model_c = src / "Sensor" / "model.c"
    model_c.write_text(model_c.read_text() + "\n/* a change */\n")
    assert [r.status for r in build_all(src, out)] == ["built"]


def test_c_error_names_the_failing_file(tmp_path):
    src = _copy_sources(tmp_path, ("Sensor",))
    model_c = src / "Sensor" / "model.c"
    model_c.write_text(
        model_c.read_text().replace(
            "measure(m);\n    return FW_OK;\n}\n\nFwStatus model_do_step",
            "measure(m)\n    return FW_OK;\n}\n\nFwStatus model_do_step",
        )
    )
    with pytest.raises(FMUBuildError) as caught:
        build_all(src, tmp_path / "out")
    message = str(caught.value)
    assert message.startswith(str(model_c))
    assert "error" in message and "Sensor (FMI 2)" in message
    assert isinstance(caught.value, PomsrlError)
    assert not (tmp_path / "out" / "Sensor.fmu").exists()


@pytest.mark.parametrize(
    "line, expected",
    [
        ('{ name = "q", causality = "state", type = "Real", start = 0.0 }', "causality 'state' is not one of"),
        (
            '{ name = "q", causality = "input", type = "Real", unit = "km/h", start = 0.0 }',
            "unit 'km/h' is not defined",
        ),
        ('{ name = "q", causality = "output", type = "Real", start = 1.0 }', "outputs are calculated"),
        ('{ name = "q", causality = "parameter", type = "Real" }', "a parameter needs a start value"),
        ('{ name = "seed", causality = "parameter", type = "Integer", start = 1 }', "names declared twice"),
        ('{ name = "double", causality = "input", type = "Real", start = 0.0 }', "not a C keyword"),
        ('{ name = "on", causality = "parameter", type = "Boolean", start = 1 }', "of a Boolean must be true or false"),
        ('{ name = "on", causality = "input", type = "Boolean", unit = "m", start = true }', "Boolean variables take"),
        (
            '{ name = "on", causality = "output", type = "Boolean", variability = "continuous" }',
            "variability 'continuous' is not allowed for a Boolean output",
        ),
    ],
)
def test_bad_model_toml_is_reported_with_file_and_variable(tmp_path, line, expected):
    src = _copy_sources(tmp_path, ("Sensor",))
    toml = src / "Sensor" / "model.toml"
    toml.write_text(toml.read_text().replace("variables = [\n", f"variables = [\n  {line},\n"))
    with pytest.raises(FMUBuildError, match=expected) as caught:
        load_model_spec(toml)
    assert str(toml) in str(caught.value)


@pytest.mark.parametrize(
    "old, new, expected",
    [
        ("stop_time = 10.0", "stop_tim = 10.0", r"unknown key\(s\) stop_tim in \[model\] of .*mean 'stop_time'"),
        ('type = "Real", unit = "m", start = 0.0, description = "True gap to the front',
         'type = "Real", units = "m", start = 0.0, description = "True gap to the front',
         r"unknown key\(s\) units in .*variables\[0\]; valid keys: .*did you mean 'unit'"),
        ('ctype = "uint64_t"', 'c_type = "uint64_t"', r"unknown key\(s\) c_type in .*\(rng\).*did you mean 'ctype'"),
    ],
)  # fmt: skip
def test_an_unknown_key_in_model_toml_is_named_with_the_close_match(tmp_path, old, new, expected):
    src = _copy_sources(tmp_path, ("Sensor",))
    toml = src / "Sensor" / "model.toml"
    assert old in toml.read_text()
    toml.write_text(toml.read_text().replace(old, new, 1))
    with pytest.raises(FMUBuildError, match=expected) as caught:
        load_model_spec(toml)
    assert str(toml) in str(caught.value)


def test_missing_sources_are_reported(tmp_path):
    with pytest.raises(FMUBuildError, match="does not exist"):
        build_all(tmp_path / "nowhere", tmp_path / "out")
    src = _copy_sources(tmp_path, ("Sensor",))
    (src / "Sensor" / "model.c").unlink()
    with pytest.raises(FMUBuildError, match=r"model\.c: missing"):
        build_model(load_model_spec(src / "Sensor" / "model.toml"), src / "framework", 2, tmp_path / "S.fmu")


def test_cli_prints_each_result(built, capsys):
    assert main(["fmus", "build"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == len(EXPECTED)
    assert all(line.split()[0] == "up-to-date" and line.endswith(".fmu") for line in lines)


def test_descriptions_cannot_break_the_generated_code(tmp_path):
    src = _copy_sources(tmp_path, ("Sensor",))
    toml = src / "Sensor" / "model.toml"
    nasty = r"ends a comment */ has \"quotes\", a \\ and a\nnewline"
    toml.write_text(toml.read_text().replace('description = "Seed of the disturbance"', f'description = "{nasty}"'))
    [result] = build_all(src, tmp_path / "out")
    seed = {v.name: v for v in read_model_description(str(result.path)).modelVariables}["seed"]
    assert seed.description == 'ends a comment */ has "quotes", a \\ and a\nnewline'
    assert validate_fmu(str(result.path)) == []
