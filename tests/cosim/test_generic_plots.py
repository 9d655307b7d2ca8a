"""A system that is not a car runs with ``pomsrl simulate`` and gets the generic plot.

The Oscillator (pythonfmu, a mass-spring-damper) has no actions and none of the car-following
signals: the command picks the constant controller and the every-signal plot by itself, and
its trajectory is fmpy's own ``simulate_fmu`` of the same FMU.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from fmpy import simulate_fmu

from pomsrl.app.cli import main
from pomsrl.cosim.recording import load_trajectory

PARAMETERS = {"k": 9.0, "c": 0.3, "x0": 0.5}


def oscillator_scenario(tmp_path: Path, fmu: Path) -> Path:
    path = tmp_path / "oscillator.toml"
    values = ", ".join(f"{k} = {v!r}" for k, v in PARAMETERS.items())
    path.write_text(f"""
[simulation]
dt = 0.1
stop_time = 5.0

[instances.osc]
fmu = "{fmu}"
parameters = {{ {values} }}

[signals]
x = "osc.x"
v = "osc.v"
""")
    return path


def test_a_non_car_system_gets_the_generic_plot_and_fmpys_trajectory(tmp_path, oscillator_fmu, capsys) -> None:
    out = tmp_path / "run"
    assert main(["simulate", str(oscillator_scenario(tmp_path, oscillator_fmu)), "--out", str(out)]) == 0
    assert "oscillator: 50 steps, t = 5 s, reached the stop time (constant controller)" in capsys.readouterr().out
    assert (out / "signals.png").stat().st_size > 0
    assert not (out / "car_following.png").exists()  # no empty car axes for an oscillator
    ours = load_trajectory(out / "trajectory.npz")
    reference = simulate_fmu(
        str(oscillator_fmu),
        stop_time=5.0,
        step_size=0.1,
        output_interval=0.1,
        start_values=PARAMETERS,
        output=["x", "v"],
    )
    np.testing.assert_allclose(ours["time"], reference["time"], rtol=0, atol=1e-12)
    assert np.ptp(ours["x"]) > 0.5  # it oscillates
    for name in ("x", "v"):
        assert np.max(np.abs(ours[name] - reference[name])) < 1e-12, name
