"""`pomsrl derive --verify` end to end on a coarse grid, and the report's verdicts."""

import json

import numpy as np
import pytest

from pomsrl.app.cli import main
from pomsrl.carfollowing.safety import SafeDistanceParams
from pomsrl.carfollowing.safety.verify import VerifyConfig, default_param_sets, verify


def test_verify_passes_and_counts_paper_failures():
    report = verify(VerifyConfig(grid_step=4.0, samples=400, deltas=(0.1, 0.01)))
    failed = [c["name"] for c in report["checks"] if not c["passed"]]
    assert report["passed"], failed
    rear = report["findings"]["paper d_b_safe [default]"]
    assert rear["unsafe_points"]["0.01"] > 0  # the printed rear formula is unsafe
    front = report["findings"]["paper d_f_safe [default]"]
    assert front["unsafe_points"]["0.01"] == 0  # without disturbance the front one is RSS
    assert report["findings"]["paper d_f_safe [disturbed]"]["unsafe_points"]["0.01"] > 0


def test_a_wrong_formula_fails_the_simulation_check(monkeypatch):
    import pomsrl.carfollowing.safety.verify as verify_module

    real = verify_module.CompiledFunction

    class TooSmall(real):
        def __call__(self, *values):
            return np.maximum(super().__call__(*values) - 0.05, 0.0)

    monkeypatch.setattr(verify_module, "CompiledFunction", TooSmall)
    config = VerifyConfig(param_sets={"default": default_param_sets()["default"]}, grid_step=8.0, deltas=(0.01,))
    checks, _, _ = verify_module.check_simulation(config)
    sim = [c for c in checks if c.name.startswith("simulation")]
    assert sim and not any(c.passed for c in sim)


def test_cli_writes_report_and_plots(tmp_path, capsys):
    params = tmp_path / "params.toml"
    params.write_text("t_react = 0.8\nb_front_max = 7.0\neps_v = 0.3\n")
    out = tmp_path / "derive"
    status = main(
        [
            "derive",
            "--verify",
            "--out",
            str(out),
            "--params",
            str(params),
            "--grid-step",
            "5",
            "--samples",
            "300",
            "--no-fmu",
        ]
    )
    printed = capsys.readouterr().out
    assert status == 0, printed
    assert "verdict: every check passed" in printed
    report = json.loads((out / "verify.json").read_text())
    assert report["passed"] and "user" in report["config"]["param_sets"]
    assert report["config"]["param_sets"]["user"]["t_react"] == 0.8
    for name in (
        "safe_distances_default.png",
        "safe_distances_disturbed.png",
        "closest_approach.png",
        "derivation.json",
    ):
        assert (out / name).stat().st_size > 0


def test_cli_refuses_unknown_parameter(tmp_path, capsys):
    params = tmp_path / "params.toml"
    params.write_text("a_max = 6.0\n")
    assert main(["derive", "--params", str(params), "--out", str(tmp_path)]) == 1
    assert "unknown key(s) a_max in safe-distance parameters; valid keys: b_ego_min," in capsys.readouterr().err


def test_the_shipped_scenario_states_one_braking_limit_so_both_variants_build():
    from pomsrl.carfollowing import DEFAULT_SCENARIO
    from pomsrl.carfollowing.safety import safe_distance_signals
    from pomsrl.cosim.scenario import load_scenario
    from pomsrl.monitor.safety.closed_form import closed_form_distance

    scenario = load_scenario(DEFAULT_SCENARIO)
    params = SafeDistanceParams.from_scenario(scenario)
    a_max = scenario.instances["front"].parameters["a_max"]
    assert params.paper_a_max() == a_max == scenario.instances["ego"].parameters["a_max"]
    v, v_f = 20.0, 10.0
    paper = {s.name: s.function for s in safe_distance_signals(params, "paper")}
    assert paper["d_f_safe"](v, v_f) == pytest.approx(v * params.t_react + (v**2 - v_f**2) / (2 * a_max))
    derived = {s.name: s.function for s in safe_distance_signals(params, "derived")}
    pair = params.pair("d_f_safe")
    assert derived["d_f_safe"](v, v_f) == pytest.approx(
        float(closed_form_distance(v, v_f, pair.t_react, pair.a_react, pair.b_follow, pair.b_lead, 0.0, 0.0))
    )
