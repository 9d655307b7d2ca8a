"""The shared FMI framework: exports, reset, FMU state, call-state rules, and refused input."""

from __future__ import annotations

import ctypes
import re
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from pomsrl.fmus.build import fmi_headers_dir

XVA = ("x", "v", "a")
FRONT = dict(profile=2, seed=3, t_brake=-1.0, t_brake_min=2.0, t_brake_max=4.0, v_min=12.0, v_max=25.0, t_change=1.0)


def header_functions(version: int) -> set[str]:
    """Every function type the FMI header declares: the oracle for what must be exported."""
    text = (fmi_headers_dir() / f"fmi{version}FunctionTypes.h").read_text()
    return {name[:-4] for name in re.findall(rf"\b(fmi{version}[A-Z]\w*TYPE)\b", text)}


@pytest.mark.parametrize("version, count", [(2, 44), (3, 75)])
def test_every_fmi_function_is_exported(_unzipped, version, count):
    names = header_functions(version)
    assert len(names) == count
    platform = "linux64" if version == 2 else "x86_64-linux"
    library = ctypes.CDLL(str(Path(_unzipped[("Vehicle", version)]) / "binaries" / platform / "Vehicle.so"))
    missing = sorted(n for n in names if not hasattr(library, n))
    assert missing == []
    assert not hasattr(library, "fw_do_step"), "framework internals must stay hidden"


def test_unsupported_function_logs_and_returns_error(open_fmu):
    ego = open_fmu("Vehicle")
    ego.initialize()
    with pytest.raises(FMICallException):
        ego.fmu.getDirectionalDerivative([16], [1], [1.0])
    assert any("fmi2GetDirectionalDerivative is not supported" in m for _, m in ego.messages)


@pytest.mark.parametrize(
    "name, version, params",
    [
        ("Vehicle", 2, dict(v0=15.0, tau_a=0.3, a_cmd=-3.0, steer_cmd=0.1)),
        ("Vehicle", 3, dict(v0=15.0, tau_a=0.3, a_cmd=-3.0, steer_cmd=0.1)),
        ("FrontDriver", 2, FRONT),
        ("Sensor", 2, dict(eps_d=1.0, eps_v=0.5, seed=9, d_f_true=20.0)),
    ],
)
def test_reset_then_new_start_values_reproduce_a_fresh_instance(open_fmu, name, version, params):
    outputs = tuple(v for v, var in open_fmu(name, version).variables.items() if var.causality == "output")
    fresh = open_fmu(name, version)
    fresh.initialize(**params)
    expected = fresh.run(0.1, 60, outputs)

    reused = open_fmu(name, version)
    reused.initialize(**{k: (v + 1 if isinstance(v, float) else v) for k, v in params.items()})
    reused.run(0.1, 25, outputs)
    reused.reset()
    reused.initialize(**params)
    assert np.array_equal(reused.run(0.1, 60, outputs), expected)


def test_reset_restores_start_values_of_unset_parameters(open_fmu):
    ego = open_fmu("Vehicle")
    ego.initialize(v0=3.0, x0=7.0)
    ego.reset()
    ego.initialize()
    assert ego.get("x", "v") == [0.0, 20.0]  # model.toml start values


@pytest.mark.parametrize(
    "name, version, params",
    [
        ("Vehicle", 2, dict(v0=15.0, a_cmd=-2.0, steer_cmd=0.05)),
        ("Vehicle", 3, dict(v0=15.0, a_cmd=-2.0, steer_cmd=0.05)),
        ("FrontDriver", 2, FRONT),
    ],
)
def test_fmu_state_get_set_and_serialize_round_trip(open_fmu, name, version, params):
    fmu = open_fmu(name, version)
    fmu.initialize(**params)
    fmu.run(0.1, 10, XVA)
    saved_time = fmu.time
    state = fmu.fmu.getFMUState()
    first = fmu.run(0.1, 30, XVA)
    fmu.fmu.setFMUState(state)
    fmu.time = saved_time
    assert np.array_equal(fmu.run(0.1, 30, XVA), first)

    blob = fmu.fmu.serializeFMUState(state)
    fmu.fmu.freeFMUState(state)
    restored = fmu.fmu.deserializeFMUState(blob)
    fmu.fmu.setFMUState(restored)
    fmu.time = saved_time
    assert np.array_equal(fmu.run(0.1, 30, XVA), first)
    fmu.fmu.freeFMUState(restored)


@pytest.mark.parametrize("version", [2, 3])
def test_wrong_guid_is_refused_at_instantiation(open_fmu, version):
    with pytest.raises(Exception, match="(?i)instantiate"):
        open_fmu("Vehicle", version, guid="{00000000-0000-0000-0000-000000000000}")


def test_wrong_guid_message_names_both_tokens(_unzipped, built):
    from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

    messages: list[str] = []
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat, msg: messages.append(msg.decode()))
    fmu = FMU2Slave(guid="{bad}", unzipDirectory=_unzipped[("Vehicle", 2)], modelIdentifier="Vehicle")
    with pytest.raises(Exception, match="Failed to instantiate model"):  # fmpy raises a bare Exception
        fmu.instantiate(callbacks=callbacks)
    expected = fmpy.read_model_description(built[("Vehicle", 2)].path).guid
    assert len(messages) == 1 and "Wrong GUID" in messages[0]
    assert "{bad}" in messages[0] and expected in messages[0]


def test_fixed_parameter_cannot_change_in_step_mode(open_fmu):
    ego = open_fmu("Vehicle")
    ego.initialize()
    with pytest.raises(FMICallException):
        ego.set(a_max=4.0)
    assert "fixed parameters can be set only before exitInitializationMode" in ego.messages[-1][1]
    ego.set(a_cmd=1.0)  # inputs can


def test_outputs_cannot_be_set(open_fmu):
    ego = open_fmu("Vehicle", 3)
    ego.initialize()
    with pytest.raises(FMICallException):
        ego.set(x=1.0)
    assert 'variable "x"' in ego.messages[-1][1] and "is an output" in ego.messages[-1][1]


def test_invalid_parameter_fails_initialisation_with_its_name(open_fmu):
    ego = open_fmu("Vehicle")
    with pytest.raises(FMICallException):
        ego.initialize(tau_a=-1.0)
    assert any("Parameter tau_a = -1 of Vehicle is invalid" in m for _, m in ego.messages)


def test_unknown_value_reference_and_wrong_type_are_refused(open_fmu):
    front = open_fmu("FrontDriver")
    front.initialize()
    with pytest.raises(FMICallException):
        front.fmu.getReal([999])
    assert "unknown value reference 999" in front.messages[-1][1]
    with pytest.raises(FMICallException):
        front.fmu.getReal([front.variables["seed"].valueReference])
    assert 'variable "seed"' in front.messages[-1][1] and "Integer" in front.messages[-1][1]
    assert front.fmu.getInteger([front.variables["seed"].valueReference]) == [0]


def test_do_step_refuses_a_wrong_time_and_a_bad_step(open_fmu):
    ego = open_fmu("Vehicle")
    ego.initialize()
    with pytest.raises(FMICallException):
        ego.fmu.doStep(5.0, 0.1)
    assert "does not match the FMU time" in ego.messages[-1][1]
    with pytest.raises(FMICallException):
        ego.fmu.doStep(0.0, -0.1)
    assert "must be finite and > 0" in ego.messages[-1][1]


def test_calls_in_the_wrong_state_are_refused(open_fmu):
    ego = open_fmu("Vehicle")
    with pytest.raises(FMICallException):
        ego.fmu.doStep(0.0, 0.1)
    assert "fmi2DoStep must not be called in state Instantiated" in ego.messages[-1][1]
