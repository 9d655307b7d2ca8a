"""CartPole: gymnasium's CartPole-v1 equations, FMI 2 = FMI 3, the tau-multiple rule, Model Exchange."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import read_model_description
from gymnasium.envs.classic_control.cartpole import CartPoleEnv

STATE = ("x", "x_dot", "theta", "theta_dot")
START = {"x0": 0.03, "x_dot0": -0.2, "theta0": 0.05, "theta_dot0": 0.1}


def _forces(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-10.0, 10.0, n)


def _gymnasium_states(forces: np.ndarray) -> np.ndarray:
    """gymnasium's own step from the same state: the force as force_mag with the action's sign."""
    env = CartPoleEnv()
    env.reset(seed=0)
    env.state = np.array([START[f"{name}0"] for name in STATE], dtype=np.float64)
    rows = [np.array(env.state)]
    for force in forces:
        env.force_mag = abs(float(force))
        env.step(1 if force >= 0.0 else 0)
        rows.append(np.array(env.state))
    env.close()
    return np.array(rows)


def _fmu_states(fmu, forces: np.ndarray, dt: float = 0.02) -> np.ndarray:
    fmu.initialize(**START)
    rows = [fmu.get(*STATE)]
    for force in forces:
        fmu.set(force=float(force))
        fmu.step(dt)
        rows.append(fmu.get(*STATE))
    return np.array(rows)


@pytest.mark.filterwarnings("ignore:.*already returned terminated:UserWarning")  # the pole falls: equations go on
@pytest.mark.parametrize("version", [2, 3])
def test_equals_gymnasium_cartpole_step_by_step(open_fmu, version):
    forces = _forces(400)
    expected = _gymnasium_states(forces)
    got = _fmu_states(open_fmu("CartPole", version), forces)
    assert np.max(np.abs(got - expected)) <= 1e-12


def test_fmi3_equals_fmi2_bit_for_bit(open_fmu):
    forces = _forces(300, seed=1)
    assert np.array_equal(_fmu_states(open_fmu("CartPole", 2), forces), _fmu_states(open_fmu("CartPole", 3), forces))


def test_a_multiple_of_tau_is_that_many_euler_steps(open_fmu):
    forces = np.repeat(_forces(50, seed=2), 1)
    one = open_fmu("CartPole")
    one.initialize(**START)
    five = open_fmu("CartPole")
    five.initialize(**START)
    for force in forces:
        one.set(force=float(force))
        for _ in range(5):
            one.step(0.02)
        five.set(force=float(force))
        five.step(0.1)
        assert five.get(*STATE) == one.get(*STATE)


def test_a_step_that_is_no_multiple_of_tau_is_refused(open_fmu):
    fmu = open_fmu("CartPole")
    fmu.initialize()
    with pytest.raises(Exception, match="DoStep"):
        fmu.step(0.03)
    assert any("not a multiple of tau = 0.02 s" in text for _, text in fmu.messages)


def test_gymnasium_defaults_are_the_parameters(built):
    md = read_model_description(str(built[("CartPole", 2)].path))
    starts = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}
    env = CartPoleEnv()
    assert starts == {
        "gravity": env.gravity,
        "masscart": env.masscart,
        "masspole": env.masspole,
        "length": env.length,
        "tau": env.tau,
        "x0": 0.0,
        "x_dot0": 0.0,
        "theta0": 0.0,
        "theta_dot0": 0.0,
    }
    assert md.coSimulation is not None and md.modelExchange is not None
    assert [d.variable.name for d in md.derivatives] == [f"der_{name}" for name in STATE]
