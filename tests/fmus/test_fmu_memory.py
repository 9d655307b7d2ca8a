"""Our FMI 2 binaries driven by a second importer written in C, under valgrind when installed:
the whole life cycle, refused calls and FMU state round trips, with no leaks or bad accesses."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
from fmpy import read_model_description

from pomsrl.fmus.build import fmi_headers_dir

HARNESS = Path(__file__).parent / "c" / "lifecycle.c"
MODELS = ("FrontDriver", "RearDriver", "Sensor", "Vehicle")


@pytest.fixture(scope="module")
def harness(tmp_path_factory: pytest.TempPathFactory) -> Path:
    exe = tmp_path_factory.mktemp("harness") / "lifecycle"
    subprocess.run(
        [
            "cc",
            "-std=c99",
            "-Wall",
            "-Werror",
            "-O1",
            "-I",
            str(fmi_headers_dir()),
            str(HARNESS),
            "-o",
            str(exe),
            "-ldl",
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    return exe


@pytest.mark.parametrize("name", MODELS)
def test_life_cycle_in_c_is_clean(harness, built, _unzipped, name):
    md = read_model_description(str(built[(name, 2)].path))
    outputs = [str(v.valueReference) for v in md.modelVariables if v.causality == "output"]
    library = Path(_unzipped[(name, 2)]) / "binaries" / "linux64" / f"{name}.so"
    command = [str(harness), str(library), md.guid, *outputs]
    valgrind = shutil.which("valgrind")
    if valgrind:
        command = [
            valgrind,
            "-q",
            "--error-exitcode=99",
            "--leak-check=full",
            "--errors-for-leak-kinds=definite,indirect",
            *command,
        ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("ok: 7 refused calls logged")
