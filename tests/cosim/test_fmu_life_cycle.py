"""An instance stopped half-way through a restart closes the way the FMI state machine allows.

A restart resets the FMU (back to state Instantiated) before it sets the start values and enters
initialisation mode; a signal or a bad start value can stop it in between. The state machines of
FMI 2.0 Co-Simulation and FMI 3.0 do not allow fmi2Terminate/fmi3Terminate in Instantiated, and
our FMUs log an error when it is called there, as a checking FMU would.
"""

from __future__ import annotations

import logging

import pytest

from pomsrl.cosim.errors import ScenarioError
from pomsrl.cosim.fmu import FMUInstance
from pomsrl.fmus.build import build_all, fmu_path


@pytest.fixture(scope="module", autouse=True)
def built_fmus() -> None:
    build_all()  # incremental: a no-op when the FMUs are up to date


def _state_errors(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [record.getMessage() for record in caplog.records if "must not be called in state" in record.getMessage()]


@pytest.mark.parametrize("version", [2, 3])
def test_a_restart_stopped_after_its_reset_frees_the_instance_without_terminate(tmp_path, caplog, version) -> None:
    instance = FMUInstance("ego", fmu_path("Vehicle", version), tmp_path / "unzip")
    caplog.set_level(logging.DEBUG)
    try:
        instance.start({"v0": 10.0}, 0.0, 30.0)
        instance.finish_initialization(0.0)
        with pytest.raises(ScenarioError, match="no_such_parameter"):
            instance.start({"no_such_parameter": 1.0}, 0.0, 30.0)  # refused after the reset
    finally:
        instance.close()
    assert not _state_errors(caplog)


def test_terminate_is_due_only_between_leaving_initialisation_and_the_next_reset(tmp_path, caplog) -> None:
    instance = FMUInstance("ego", fmu_path("Vehicle", 2), tmp_path / "unzip")
    try:
        instance.start({"v0": 10.0}, 0.0, 30.0)
        assert not instance.initialized  # initialisation mode: not yet
        instance.finish_initialization(0.0)
        assert instance.initialized
        instance.start({"v0": 12.0}, 0.0, 30.0)
        assert not instance.initialized  # reset, then initialisation mode again
        instance.finish_initialization(0.0)
    finally:
        instance.close()
    assert not instance.instantiated
    assert not _state_errors(caplog)
