"""The disturbance study on the real FMUs and monitor, at a tiny scale."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pomsrl.app.cli import main
from pomsrl.app.experiments.disturbance import DisturbanceConfig, run_disturbance_study
from pomsrl.app.experiments.stats import mean_ci, permutation_p_value


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict]]:
    out = tmp_path_factory.mktemp("disturbance")
    rows = run_disturbance_study(DisturbanceConfig(eps=(0.0, 5.0), seeds=(0, 1)), out, progress=False)
    return out, rows


def test_writes_figures_table_and_traces(study) -> None:
    out, rows = study
    for name in ("fig6_gaps.png", "fig7_monitoring.png", "table.csv", "summary.json", "traces.npz", "config.json"):
        assert (out / name).stat().st_size > 0, name
    assert [row["eps"] for row in rows] == [0.0, 5.0]
    assert all(row["episodes"] == 2 for row in rows)


def test_disturbance_stays_within_its_bound(study) -> None:
    out, _ = study
    with np.load(out / "traces.npz") as traces:
        clean = traces["eps0_seed0_d_f"] - traces["eps0_seed0_d_f_true"]
        noisy = traces["eps5_seed0_d_f"] - traces["eps5_seed0_d_f_true"]
        # every episode's clock starts at 0 (the study reuses one co-simulation)
        assert traces["eps5_seed1_time"][0] == 0.0 and traces["eps5_seed1_time"][1] == pytest.approx(0.1)
    assert np.all(clean == 0.0)
    assert np.max(np.abs(noisy)) <= 5.0 and np.max(np.abs(noisy)) > 1.0


def test_larger_bound_lowers_robustness(study) -> None:
    out, rows = study
    summary = json.loads((out / "summary.json").read_text())
    by_seed = {(e["eps"], e["seed"]): e["min_rho"] for e in summary["episodes"]}
    # the safe distances grow by the bound; the worst-case margin shrinks accordingly
    assert all(by_seed[(5.0, s)] < by_seed[(0.0, s)] for s in (0, 1))
    assert rows[1]["min_rho_mean"] < rows[0]["min_rho_mean"]


def test_command_line_reports_the_table(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["experiment", "disturbance", "--eps", "0,2", "--seeds", "1", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "first violation" in printed and "fig7_monitoring.png" in printed


def test_bad_bound_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["experiment", "disturbance", "--eps", "-1", "--out", str(tmp_path)]) == 1
    assert "disturbance bounds must be >= 0" in capsys.readouterr().err


def test_bootstrap_interval_and_permutation_test() -> None:
    rng = np.random.default_rng(0)
    sample = rng.normal(3.0, 1.0, size=40)
    estimate = mean_ci(sample)
    assert estimate.low < 3.0 < estimate.high and estimate.low < estimate.mean < estimate.high
    assert mean_ci([np.nan, 2.0]).n == 1
    assert permutation_p_value(sample, sample + 2.0) < 0.01
    assert permutation_p_value(sample, rng.permutation(sample)) > 0.5
