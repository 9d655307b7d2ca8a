"""Build the misbehaving test FMU (tests/cosim/faulty/Faulty) and scenarios that use it."""

from __future__ import annotations

from pathlib import Path

from pomsrl.fmus import build_folder

MODEL = Path(__file__).resolve().parent / "faulty" / "Faulty"


def faulty_fmu(folder: Path) -> Path:
    """The FMI 2 Faulty.fmu, built into ``folder`` (incremental)."""
    target = folder / "Faulty.fmu"
    build_folder(MODEL, target, fmi_versions=(2,))
    return target


def faulty_scenario(folder: Path, fault: int, at_step: int = 3, stop_time: float = 2.0) -> Path:
    """A scenario of one Faulty instance named ``bad`` (fault 0 none, 1 hang, 2 segfault)."""
    fmu = faulty_fmu(folder)
    path = folder / f"faulty-{fault}.toml"
    path.write_text(f"""
[simulation]
dt = 0.1
stop_time = {stop_time}

[instances.bad]
fmu = "{fmu}"
parameters = {{ fault = {fault}, at_step = {at_step} }}

[actions.push]
to = "bad.u"
range = [-1.0, 1.0]

[signals]
y = "bad.y"
""")
    return path
