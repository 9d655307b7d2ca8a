"""`pomsrl derive --verify` end to end on a coarse grid, and the report's verdicts."""

import json

import numpy as np

from monitor.safety import SafeDistanceParams
from monitor.safety.verify import DEFAULT_PARAM_SETS, VerifyConfig, verify
from pomsrl.cli import main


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
    import monitor.safety.verify as verify_module

    real = verify_module.CompiledFunction

    class TooSmall(real):
        def __call__(self, *values):
            return np.maximum(super().__call__(*values) - 0.05, 0.0)

    monkeypatch.setattr(verify_module, "CompiledFunction", TooSmall)
    config = VerifyConfig(param_sets={"default": DEFAULT_PARAM_SETS["default"]}, grid_step=8.0, deltas=(0.01,))
    checks, _, _ = verify_module.check_simulation(config)
    sim = [c for c in checks if c.name.startswith("simulation")]
    assert sim and not any(c.passed for c in sim)


def test_cli_writes_report_and_plots(tmp_path, capsys):
    params = tmp_path / "params.toml"
    params.write_text("t_react = 0.8\nb_front_max = 7.0\neps_v = 0.3\n")
    out = tmp_path / "derive"
    status = main(["derive", "--verify", "--out", str(out), "--params", str(params),
                   "--grid-step", "5", "--samples", "300", "--no-fmu"])
    printed = capsys.readouterr().out
    assert status == 0, printed
    assert "verdict: every check passed" in printed
    report = json.loads((out / "verify.json").read_text())
    assert report["passed"] and "user" in report["config"]["param_sets"]
    assert report["config"]["param_sets"]["user"]["t_react"] == 0.8
    for name in ("safe_distances_default.png", "safe_distances_disturbed.png", "closest_approach.png", "derivation.json"):
        assert (out / name).stat().st_size > 0


def test_cli_refuses_unknown_parameter(tmp_path, capsys):
    params = tmp_path / "params.toml"
    params.write_text("a_max = 6.0\n")
    assert main(["derive", "--params", str(params), "--out", str(tmp_path)]) == 1
    assert "unknown keys ['a_max']" in capsys.readouterr().err


def test_default_params_are_uniform_so_both_variants_build():
    assert SafeDistanceParams().paper_a_max() == 8.0
