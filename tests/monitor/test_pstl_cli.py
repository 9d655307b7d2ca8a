"""``pomsrl spec check`` and ``pomsrl spec eval`` run end to end through the real CLI entry."""

from __future__ import annotations

import numpy as np

from pomsrl import monitor
from pomsrl.app.cli import main
from pomsrl.carfollowing.defaults import PAPER_SPEC


def test_check_prints_ast_horizon_and_signals(capsys):
    assert main(["spec", "check", PAPER_SPEC, "--dt", "0.1"]) == 0
    out = capsys.readouterr().out
    assert "horizon:  4 s = 40 steps (h-MDP history of 41 samples)" in out
    assert "signals:  d_b, d_b_safe, d_f, d_f_safe" in out
    assert "  Historically [0.0, 2.0]\n    And\n      Compare >" in out


def test_check_error_has_caret_and_exit_status_1(capsys):
    assert main(["spec", "check", "once[0, 0.25](x > 1)", "--dt", "0.1"]) == 1
    err = capsys.readouterr().err
    assert "1:5: bound 0.25 s is not a multiple of dt = 0.1 s" in err
    assert "\n      ^^^^^^^^^\n" in err


def test_eval_writes_robustness_csv_and_plot(tmp_path, capsys):
    t = np.round(np.arange(0, 5, 0.1), 10)
    v = 10 + np.sin(t)
    d_f = 18 - 6 * np.sin(t)
    trace = tmp_path / "trajectory.csv"
    rows = ["time,v,d_f"] + [",".join(map(repr, r)) for r in zip(t.tolist(), v.tolist(), d_f.tolist())]
    trace.write_text("\n".join(rows) + "\n")
    out_csv, png = tmp_path / "rho.csv", tmp_path / "rho.png"
    spec = "historically[0, 1](d_f > d_f_safe)"
    derived = "d_f_safe = 1.0*v + v^2/16"
    assert (
        main(["spec", "eval", spec, str(trace), "--derived", derived, "--out", str(out_csv), "--plot", str(png)]) == 0
    )
    table = np.loadtxt(out_csv, delimiter=",", skiprows=1)
    expected = monitor.evaluate(spec, {"v": v, "d_f": d_f}, 0.1, derived=[monitor.expression_signal(derived)])
    assert np.array_equal(table[:, 1], expected)
    assert np.array_equal(table[:, 2], (expected >= 0).astype(float))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "first violation: t = " in capsys.readouterr().out


def test_eval_reports_uneven_time_and_unknown_signal(tmp_path, capsys):
    trace = tmp_path / "bad.csv"
    trace.write_text("time,x\n0,1\n0.1,2\n0.3,3\n")
    assert main(["spec", "eval", "x > 0", str(trace)]) == 1
    uneven = "time column is not sampled every dt = 0.1 s: line 4 is 0.2 s after the one before"
    assert uneven in capsys.readouterr().err
    # --dt does not hide a time column that disagrees with it (issue 12)
    assert main(["spec", "eval", "x > 0", str(trace), "--dt", "0.1"]) == 1
    assert "time column is not sampled every dt = 0.1 s" in capsys.readouterr().err
    trace.write_text("time,x\n0,1\n0.1,2\n0.2,3\n")
    assert main(["spec", "eval", "y > 0", str(trace), "--dt", "0.1"]) == 1
    assert "known signals: time, x" in capsys.readouterr().err


def test_eval_with_the_casadi_safe_distances(tmp_path, capsys):
    from pomsrl.carfollowing.safety import SafeDistanceParams, safe_distance_signals

    t = np.arange(60) * 0.1
    columns = {
        "time": t,
        "v": 12 + np.sin(t),
        "v_f": 11 + np.cos(t),
        "v_b": 12 + 0 * t,
        "d_f": 30 - 2 * t,
        "d_b": 25 + t,
    }
    trace = tmp_path / "trajectory.npz"
    np.savez(trace, **columns)
    out_csv = tmp_path / "rho.csv"
    assert main(["spec", "eval", PAPER_SPEC, str(trace), "--safe-distances", "derived", "--out", str(out_csv)]) == 0
    expected = monitor.evaluate(
        PAPER_SPEC, columns, 0.1, derived=safe_distance_signals(SafeDistanceParams.uniform(8.0))
    )
    assert np.array_equal(np.loadtxt(out_csv, delimiter=",", skiprows=1)[:, 1], expected)
