"""What a comparison's runs are measured against, on the very episodes their tests ran.

Every run of a comparison reports its best policy on the held-out test episodes (``eval_seed``,
``eval_episodes`` of the shared config). Two references are scored on those same episodes, once,
after the training, and kept next to the runs so that the aggregation only reads files:

- the baseline controllers (``OUT/baselines.json``): IDM, stop, the MPC and the oracle, whose
  return is the 100 % of "% of oracle" (:mod:`pomsrl.carfollowing.baselines`);
- each run's best policy under the car-following shield (``OUT/ALGO/seed-N/shielded_test.json``):
  the runs train without it, so their test is unshielded, and this says what the shield adds.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

BASELINES_FILE = "baselines.json"
SHIELDED_FILE = "shielded_test.json"
REFERENCE_BASELINES = ("idm", "stop", "mpc", "oracle")
"""The baselines every comparison is scored against."""
SHIELD = "car-following"


def score_baselines(
    out: Path, names: Sequence[str] = REFERENCE_BASELINES, report: Callable[[str], None] = print
) -> dict[str, Any]:
    """The baselines on the comparison's test episodes (``OUT/baselines.json``; each computed once)."""
    path = out / BASELINES_FILE
    scores: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {}
    missing = [name for name in names if name not in scores]
    if not missing:
        return scores
    from pomsrl.agents.config import load_config
    from pomsrl.agents.gym_setup import make_env
    from pomsrl.carfollowing.baselines import score_baseline

    cfg = load_config(out / "train_config.toml")
    test = cfg.train
    envs = [make_env(cfg.env) for _ in range(max(1, min(test.n_envs, test.eval_episodes)))]
    scores.update(eval_seed=test.eval_seed, episodes=test.eval_episodes)
    try:
        for name in missing:
            report(f"scoring the {name} baseline on the {test.eval_episodes} test episodes")
            rows, summary = score_baseline(
                name, envs, test.eval_episodes, eval_seed=test.eval_seed, rho_key=test.rho_key
            )
            scores[name] = {**summary, "returns": [row["return"] for row in rows]}
    finally:
        for env in envs:
            env.close()
    path.write_text(json.dumps(scores, indent=2))
    return scores


def score_shielded(run: Path) -> dict[str, float]:
    """A run's best policy on its test episodes with the car-following shield (computed once)."""
    path = run / SHIELDED_FILE
    if path.exists():
        return json.loads(path.read_text())
    from pomsrl.agents.shield import make_shield
    from pomsrl.agents.training import load_agent

    trainer = load_agent(run, "best")
    try:
        shield = trainer.shield or make_shield(SHIELD, trainer.evaluation_envs()[0])
        _, summary = trainer.evaluate(shield=shield)
    finally:
        trainer.close()
    path.write_text(json.dumps(summary, indent=2))
    return summary
