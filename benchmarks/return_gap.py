"""Where a trained policy's return differs from the IDM controller's, episode by episode.

On the car-following task the best learners drive as IDM does along the road; what is left
between them is lateral and at the very end. For each held-out test episode this reports, for
the policy and for IDM: the return, what the lane term cost (the reward with the measured
lateral offset minus the reward at offset 0, summed), what the headway term cost (the same
against an infinite front gap: following closer than the time gap), the largest lateral offset, the gap to
the front car at the last step and the mean speed. Both run on the same seeds and reward as
``pomsrl evaluate``. Run: ``python -m benchmarks.return_gap [RUN_DIR] [--quick]`` (default: the
shipped pom-sddpg policy).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from benchmarks.report import Size, argument_parser, write_report
from pomsrl.agents.evaluation import Policy, evaluate_policy
from pomsrl.agents.training import load_agent
from pomsrl.carfollowing.baselines import baseline_policy
from pomsrl.carfollowing.defaults import policy_folder

EPISODES = Size(full=20, quick=2)
"""Held-out test episodes per controller (full: as many as ``pomsrl evaluate``)."""


def _recorded(policy: Policy, env: Any, steps: list[dict[str, float]]) -> Policy:
    """``policy``, also noting the signals it acts on (one environment, so one row per step)."""

    def act(observations: np.ndarray) -> np.ndarray:
        steps.append(env.signals)
        return policy(observations)

    return act


def _per_episode(env: Any, rows: list[dict[str, Any]], steps: list[dict[str, float]]) -> list[dict[str, float]]:
    episodes, start = [], 0
    for row in rows:
        signals = steps[start : start + row["length"]]
        start += row["length"]
        actual = [env.reward(s["v_true"], s["d_f_true"], s["lat_offset"], False) for s in signals]
        centred = [env.reward(s["v_true"], s["d_f_true"], 0.0, False) for s in signals]
        unhindered = [env.reward(s["v_true"], math.inf, s["lat_offset"], False) for s in signals]
        episodes.append(
            {
                "return": row["return"],
                "lane cost": sum(centred) - sum(actual),
                "headway cost": sum(unhindered) - sum(actual),
                "max |offset| m": max(abs(s["lat_offset"]) for s in signals),
                "final gap m": signals[-1]["d_f_true"],
                "mean speed m/s": float(np.mean([s["v_true"] for s in signals])),
            }
        )
    return episodes


def main(quick: bool = False, run_dir: str = "pom-sddpg") -> None:
    run = policy_folder(run_dir)
    torch.set_num_threads(1)
    trainer = load_agent(run)
    try:
        envs = trainer.evaluation_envs(1)[:1]
        env = envs[0].unwrapped
        train = trainer.cfg.train
        options = {
            "history": trainer.history,
            "episodes": EPISODES(quick),
            "eval_seed": train.eval_seed,
            "rho_key": train.rho_key,
        }
        results = {}
        for name, policy in (("policy", trainer.agent.act), ("idm", baseline_policy("idm", env))):
            steps: list[dict[str, float]] = []
            with torch.no_grad():
                rows = evaluate_policy(envs, _recorded(policy, env, steps), **options)
            results[name] = _per_episode(env, rows, steps)
    finally:
        trainer.close()
    table = [
        {
            "controller": name,
            **{key: float(np.mean([episode[key] for episode in episodes])) for key in episodes[0]},
            "worst lane cost": max(episode["lane cost"] for episode in episodes),
        }
        for name, episodes in results.items()
    ]
    write_report("return_gap", table, quick=quick, run=str(run), episodes=results)


if __name__ == "__main__":
    parser = argument_parser(__doc__)
    parser.add_argument("run_dir", nargs="?", default="pom-sddpg", metavar="RUN_DIR", help="a run or shipped policy")
    main(**vars(parser.parse_args()))
