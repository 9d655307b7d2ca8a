"""The reported policy: the best validations kept, confirmed on fresh episodes, the best of those chosen."""

import json

import pytest
import torch
from agent_helpers import tiny

from pomsrl.agents.checkpoint import load_checkpoint
from pomsrl.agents.errors import AgentConfigError
from pomsrl.agents.selection import Candidate, Candidates, confirm
from pomsrl.agents.training import load_agent, train


def _policy(value: float) -> dict:
    return {"actor": {"weight": torch.full((2,), value)}}


def test_candidates_keep_the_best_validations_as_copies():
    kept = Candidates(2)
    policy = _policy(1.0)
    kept.offer(10, {"return_mean": 5.0}, policy)
    policy["actor"]["weight"] += 100  # the actor trains on: the kept copy must not move
    kept.offer(20, {"return_mean": 7.0}, _policy(2.0))
    kept.offer(30, {"return_mean": 5.0}, _policy(3.0))  # ties the worst kept: the earlier stays
    kept.offer(20, {"return_mean": 9.0}, _policy(4.0))  # the same validation again (a resume): ignored
    assert [(c.step, c.score) for c in kept.best] == [(20, 7.0), (10, 5.0)]
    assert kept.best[1].policy["actor"]["weight"].tolist() == [1.0, 1.0]
    kept.offer(40, {"return_mean": 6.0}, _policy(5.0))
    assert [c.step for c in kept.best] == [20, 40]
    restored = Candidates(2)
    restored.load(kept.state())
    assert [(c.step, c.score, c.policy["actor"]["weight"][0].item()) for c in restored.best] == [
        (20, 7.0, 2.0),
        (40, 6.0, 5.0),
    ]


def test_confirm_scores_every_candidate_but_a_lone_one():
    scored = []

    def score(candidate):
        scored.append(candidate.step)
        return {"return_mean": {10: 1.0, 20: 3.0, 30: 3.0}[candidate.step]}

    three = [Candidate(step, {"return_mean": 0.0}, {}) for step in (10, 20, 30)]
    chosen, best = confirm(three, score)
    assert (chosen.step, best, scored) == (20, 3.0, [10, 20, 30])  # ties: the earlier (better validated) one
    assert confirm(three[:1], score)[1] is None and scored == [10, 20, 30]


def _rows(run_dir, kind):
    lines = (run_dir / "metrics.jsonl").read_text().splitlines()
    return [row for row in map(json.loads, lines) if row["kind"] == kind]


def test_the_best_confirmed_candidate_becomes_best_pt_and_is_the_tested_policy(tmp_path):
    cfg = tiny(
        train={
            "total_steps": 1600,
            "eval_every": 200,
            "confirm_candidates": 3,
            "confirm_episodes": 3,
            "eval_episodes": 2,
        }
    )
    result = train(cfg, tmp_path / "run")
    validations = _rows(tmp_path / "run", "eval")
    confirmed = _rows(tmp_path / "run", "confirm")
    best_three = sorted(validations, key=lambda row: -row["return_mean"])[:3]
    assert sorted(row["candidate_step"] for row in confirmed) == sorted(row["step"] for row in best_three)
    winner = max(confirmed, key=lambda row: row["return_mean"])
    saved = load_checkpoint(tmp_path / "run", "best.pt")["evaluation"]
    assert saved["step"] == winner["candidate_step"] and saved["confirm_return_mean"] == winner["return_mean"]
    # independently: best.pt re-scored on the confirmation and the test episodes gives the recorded numbers
    agent = load_agent(tmp_path / "run")
    try:
        _, again = agent.evaluate(episodes=3, seed=cfg.train.confirm_seed)
        _, test = agent.evaluate()
    finally:
        agent.close()
    assert again["return_mean"] == winner["return_mean"]
    assert test["return_mean"] == result.evaluation["return_mean"] == _rows(tmp_path / "run", "test")[0]["return_mean"]


def test_one_candidate_means_no_confirmation(tmp_path):
    train(tiny(train={"total_steps": 600, "eval_every": 200}), tmp_path / "run")
    assert _rows(tmp_path / "run", "confirm") == []
    assert load_checkpoint(tmp_path / "run", "best.pt")["evaluation"]["return_mean"] == max(
        row["return_mean"] for row in _rows(tmp_path / "run", "eval")
    )


@pytest.mark.parametrize(
    ("train_values", "message"),
    [
        ({"confirm_candidates": 0}, "train.confirm_candidates must be >= 1 (1 = no confirmation), got 0"),
        ({"confirm_episodes": 0}, "train.confirm_episodes must be >= 1, got 0"),
        ({"confirm_seed": 1_000_000}, "train.confirm_seed 1000000 repeats the validation or test episodes"),
    ],
)
def test_bad_confirmation_settings_are_refused(train_values, message):
    with pytest.raises(AgentConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        tiny(train=train_values)
