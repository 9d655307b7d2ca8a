"""``pomsrl demo``: three processes, a short session, files written, every service stopped."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np

from agents.car_following_env import CarFollowingEnv


def test_demo_writes_its_results_and_stops_the_services(tmp_path):
    out = tmp_path / "demo"
    done = subprocess.run([sys.executable, "-m", "pomsrl", "demo", "--out", str(out), "--episodes", "2",
                           "--policy", "random", "--seed", "5"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "services stopped: cosim exit 0, monitor exit 0" in done.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["error"] is None and len(summary["episodes"]) == 2
    assert all(s["exit_code"] == 0 and s["stop_s"] is not None for s in summary["services"].values())
    assert {"config.toml", "episodes.csv", "steps.csv", "logs"} <= {p.name for p in out.iterdir()}
    assert "monitor" in (out / "logs" / "monitor.log").read_text()
    with open(out / "steps.csv") as f:
        steps = list(csv.DictReader(f))
    assert len(steps) == sum(e["steps"] for e in summary["episodes"])
    # replaying the recorded actions in-process gives the recorded rewards and robustness
    env = CarFollowingEnv()
    try:
        for episode in summary["episodes"]:
            env.reset(seed=episode["seed"])
            rows = [r for r in steps if int(r["episode"]) == episode["episode"]]
            for row in rows:
                action = np.array([float(row["acceleration"]), float(row["steering"])], dtype=np.float32)
                _, reward, _, _, info = env.step(action)
                assert (reward, info["rho"]) == (float(row["reward"]), float(row["rho"]))
    finally:
        env.close()
