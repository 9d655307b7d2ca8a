"""Learners by name and the one table of algorithms: DDPG registered, unknown names refused with
the known ones, and a second learner, registered here, trained for real through the Trainer."""

from typing import Any

import numpy as np
import pytest
import torch
from agent_helpers import metrics_rows, tiny

from pomsrl.agents.algorithms import ALGORITHMS, BASELINE
from pomsrl.agents.checkpoint import load_checkpoint
from pomsrl.agents.config import AgentConfig, config_from_dict
from pomsrl.agents.ddpg import DDPG
from pomsrl.agents.errors import AgentConfigError, CheckpointError
from pomsrl.agents.learners import LEARNERS, LearnerEntry, UpdateResult, make_learner
from pomsrl.agents.pack import train_pack
from pomsrl.agents.replay import ReplaySample
from pomsrl.agents.training import Trainer, load_agent, resume, train


class LinearLearner:
    """A second learner, as small as one gets: a tanh-linear actor and a linear Q(s, a), one SGD
    step each per update (TD on the critic, deterministic policy gradient on the actor)."""

    def __init__(self, obs_dim: int, action_dim: int, cfg: AgentConfig, history: int) -> None:
        self.actor = torch.nn.Linear(obs_dim, action_dim)
        self.critic = torch.nn.Linear(obs_dim + action_dim, 1)
        self.actor_optimizer = torch.optim.SGD(self.actor.parameters(), lr=1e-3)
        self.critic_optimizer = torch.optim.SGD(self.critic.parameters(), lr=1e-3)
        self.gamma = cfg.gamma
        self.mean, self.std = torch.zeros(obs_dim), torch.ones(obs_dim)
        self.updates = 0

    def _policy(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.actor((obs - self.mean) / self.std))

    def _q(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return self.critic(torch.cat([obs, actions], dim=-1)).squeeze(-1)

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        return self._policy(torch.from_numpy(np.asarray(obs, dtype=np.float32))).numpy()

    def update(self, batch: ReplaySample) -> UpdateResult:
        obs, next_obs = torch.from_numpy(batch.observations), torch.from_numpy(batch.next_observations)
        discount = self.gamma if batch.discounts is None else torch.from_numpy(batch.discounts)
        with torch.no_grad():
            target = self._q(next_obs, self._policy(next_obs))
            y = torch.from_numpy(batch.rewards) + discount * (1.0 - torch.from_numpy(batch.terminated)) * target
        td_errors = self._q(obs, torch.from_numpy(batch.actions)) - y
        critic_loss = (torch.from_numpy(batch.weights) * td_errors.square()).mean()
        self.critic_optimizer.zero_grad()
        critic_loss.backward()
        self.critic_optimizer.step()
        actor_loss = -self._q(obs, self._policy(obs)).mean()
        self.actor_optimizer.zero_grad()
        actor_loss.backward(inputs=list(self.actor.parameters()))
        self.actor_optimizer.step()
        self.updates += 1
        return UpdateResult(critic_loss.detach(), actor_loss.detach(), td_errors.detach().numpy())

    def set_input_statistics(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        self.mean, self.std = mean.clone(), std.clone()

    def policy_state(self) -> dict[str, Any]:
        return {"actor": self.actor.state_dict(), "input": {"mean": self.mean, "std": self.std}}

    def load_policy(self, policy: dict[str, Any]) -> None:
        self.actor.load_state_dict(policy["actor"])
        self.set_input_statistics(policy["input"]["mean"], policy["input"]["std"])

    def state_dict(self) -> dict[str, Any]:
        parts = ("actor", "critic", "actor_optimizer", "critic_optimizer")
        return {
            **{name: getattr(self, name).state_dict() for name in parts},
            **self.policy_state(),
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name in ("critic", "actor_optimizer", "critic_optimizer"):
            getattr(self, name).load_state_dict(state[name])
        self.load_policy(state)
        self.updates = int(state["updates"])


@pytest.fixture
def linear(monkeypatch):
    """The linear learner registered as "linear" for one test (no pack: it has no packed variant)."""
    monkeypatch.setitem(LEARNERS, "linear", LearnerEntry(LinearLearner))
    return "linear"


def test_the_algorithm_table_is_the_one_list_of_names():
    from pomsrl.app.cli import build_parser
    from pomsrl.app.experiments.aggregate import CLAIMS
    from pomsrl.app.experiments.compare import CompareConfig

    assert list(ALGORITHMS) == ["ddpg", "rrs-sddpg", "rper-sddpg", "pom-sddpg"] and BASELINE == "ddpg"
    assert CompareConfig().algos == tuple(ALGORITHMS)
    assert {algo for algo, *_ in CLAIMS} == set(ALGORITHMS) - {BASELINE}
    assert config_from_dict({}).algo == BASELINE
    commands = build_parser()._subparsers._group_actions[0].choices  # type: ignore[union-attr]
    algo = next(a for a in commands["train"]._actions if "--algo" in a.option_strings)
    assert all(name in algo.help for name in ALGORITHMS)


def test_ddpg_is_the_registered_learner_the_trainer_builds(tmp_path):
    assert set(LEARNERS) == {"ddpg"} and LEARNERS["ddpg"].pack is not None
    assert config_from_dict({}).agent.learner == "ddpg"
    trainer = Trainer(tiny(), tmp_path)
    try:
        assert type(trainer.agent) is DDPG
        assert trainer.compatibility()["learner"] == "ddpg"
    finally:
        trainer.close()


def test_an_unknown_learner_is_refused_with_the_registered_ones(linear):
    with pytest.raises(AgentConfigError, match=r"agent.learner = 'sac' is not valid; choose one of ddpg, linear$"):
        config_from_dict({"agent": {"learner": "sac"}})
    with pytest.raises(AgentConfigError, match=r"^unknown learner 'sac'; registered: ddpg, linear$"):
        make_learner("sac", 3, 1, AgentConfig(), 1)


def test_a_registered_learner_trains_through_the_trainer(tmp_path, linear):
    cfg = tiny(agent={"learner": linear, "input_norm": "warmup"}, train={"total_steps": 400})
    result = train(cfg, tmp_path / "run")
    assert (result.steps, result.episodes, result.updates) == (400, 2, 300)
    rows = metrics_rows(tmp_path / "run")
    assert np.isfinite(rows[1]["critic_loss"]) and np.isfinite(rows[1]["actor_loss"])
    assert np.isfinite(result.evaluation["return_mean"])
    checkpoint = load_checkpoint(tmp_path / "run")
    assert checkpoint["compatibility"]["learner"] == linear
    assert set(checkpoint["agent"]) == {"actor", "critic", "actor_optimizer", "critic_optimizer", "input", "updates"}
    assert not torch.equal(checkpoint["agent"]["input"]["std"], torch.ones(3))  # the warm-up's statistics
    trained = load_agent(tmp_path / "run")
    try:
        assert type(trained.agent) is LinearLearner
        assert trained.agent.act(np.zeros((2, 3), dtype=np.float32)).shape == (2, 1)
    finally:
        trained.close()


def test_a_run_of_one_learner_is_not_resumed_by_another(tmp_path, linear):
    cfg = tiny(agent={"learner": linear}, train={"total_steps": 200, "checkpoint_every": 100})
    train(cfg, tmp_path / "run")
    config = tmp_path / "run" / "config.toml"
    config.write_text(config.read_text().replace('learner = "linear"', 'learner = "ddpg"'))
    with pytest.raises(
        CheckpointError, match=r"incompatible with this run: learner: checkpoint has 'linear', this run 'ddpg'"
    ):
        resume(tmp_path / "run")


def test_checkpoints_from_before_the_learners_table_are_ddpg_ones(tmp_path):
    from pomsrl.agents.checkpoint import check_compatible

    current = {"algo": "ddpg", "learner": "ddpg"}
    check_compatible(tmp_path / "checkpoint.pt", {"algo": "ddpg"}, current)
    with pytest.raises(CheckpointError, match="learner: checkpoint has 'ddpg', this run 'linear'"):
        check_compatible(tmp_path / "checkpoint.pt", {"algo": "ddpg"}, {**current, "learner": "linear"})


def test_a_learner_without_a_packed_variant_trains_no_pack(tmp_path, linear):
    with pytest.raises(AgentConfigError, match=r"learner 'linear' has no packed variant: train its seeds one by one"):
        train_pack(tiny(agent={"learner": linear}), [0, 1], tmp_path / "pack")
    assert not (tmp_path / "pack").exists()
