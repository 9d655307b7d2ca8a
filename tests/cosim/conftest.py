"""Fixtures for the co-simulation tests: third-party FMUs built with pythonfmu (a tool other than ours)."""

from __future__ import annotations

from pathlib import Path

import pytest
from pythonfmu_build import build_with_pythonfmu


@pytest.fixture(scope="session")
def force_car_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """ForceCar.fmu (force inputs, km/h output), built once per test session."""
    return build_with_pythonfmu("ForceCar", tmp_path_factory.mktemp("pythonfmu"))


@pytest.fixture(scope="session")
def throttle_car_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """ThrottleCar.fmu (one pedal in [-1, 1], local speed state, outputs set on leaving initialisation)."""
    return build_with_pythonfmu("ThrottleCar", tmp_path_factory.mktemp("pythonfmu"))


@pytest.fixture(scope="session")
def oscillator_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Oscillator.fmu, a mass-spring-damper: a third-party FMU that is not a car."""
    return build_with_pythonfmu("Oscillator", tmp_path_factory.mktemp("pythonfmu"))


FORCE_CAR_SCENARIO = """
[simulation]
dt = 0.1
stop_time = 5.0

[instances.car]
fmu = "{fmu}"
parameters = {{ start_speed = 20.0, mass = 1500.0 {extra} }}

[actions.acceleration]
range = [-8.0, 3.0]
to = [
    {{ var = "car.F_drive", gain = 1500.0, clamp = [0.0, 1e9] }},
    {{ var = "car.F_brake", gain = -1500.0, clamp = [0.0, 1e9] }},
]

[signals]
x = "car.position"
v = "car.speed_kmh"
"""


@pytest.fixture
def force_car_scenario(force_car_fmu: Path, tmp_path: Path):
    """Write a ForceCar scenario; ``extra`` adds start values, ``body`` replaces the signals part."""

    def write(extra: str = "", append: str = "", convert_speed: bool = True) -> Path:
        text = FORCE_CAR_SCENARIO.format(fmu=force_car_fmu, extra=extra)
        if convert_speed:
            text = text.replace('v = "car.speed_kmh"', 'v = "car.speed_kmh / 3.6"')
        path = tmp_path / "force_car.toml"
        path.write_text(text + append)
        return path

    return write
