"""Configuration: algorithms as presets, clear errors for unknown keys and contradictions, CLI."""

import numpy as np
import pytest
from agent_helpers import PendulumWithRho, tiny

from pomsrl.agents.config import config_from_dict, load_config
from pomsrl.agents.errors import AgentConfigError
from pomsrl.agents.metrics import MetricsLog
from pomsrl.agents.replay import RankPrioritizedReplay, UniformReplay
from pomsrl.agents.training import Trainer
from pomsrl.app.cli import main


@pytest.mark.parametrize(
    ("algo", "shaped", "buffer", "history"),
    [
        ("ddpg", False, UniformReplay, 1),
        ("rrs-sddpg", True, UniformReplay, 1),
        ("rper-sddpg", False, RankPrioritizedReplay, 1),
        ("pom-sddpg", True, RankPrioritizedReplay, PendulumWithRho.spec_horizon_steps + 1),
    ],
)
def test_each_algorithm_learns_from_what_the_paper_says(tmp_path, algo, shaped, buffer, history):
    """What the run does, not what the preset table says: stored rewards, replay, observation."""
    trainer = Trainer(tiny(algo, train={"total_steps": 50, "learning_starts": 50}), tmp_path)
    try:
        metrics = MetricsLog(tmp_path)
        for _ in range(50):
            trainer.advance(metrics)
        reported = np.array(trainer.envs.envs[0].get_wrapper_attr("log"))
        stored = trainer.buffer.storage.rewards[: len(reported)]
        eta = trainer.cfg.eta
        expected = reported[:, 0] + eta * np.tanh(reported[:, 1] / trainer.cfg.rho_scale) if shaped else reported[:, 0]
        assert (eta > 0) == shaped
        np.testing.assert_allclose(stored, expected.astype(np.float32), rtol=1e-6)
        assert type(trainer.buffer) is buffer
        assert trainer.history == history
        assert trainer.obs_dim == history * trainer.envs.single_observation_space.shape[0]
    finally:
        trainer.close()


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"algo": "td3"}, "unknown algorithm 'td3'; valid: ddpg, rrs-sddpg, rper-sddpg, pom-sddpg"),
        (
            {"sead": 1},
            "unknown config key(s) sead in the top level; valid keys: algo, seed, eta, shaping, rho_scale, env,",
        ),
        ({"agent": {"hiden": [3]}}, "unknown config key(s) hiden in [agent]; valid keys: actor_hidden,"),
        ({"eta": 0.5}, "algorithm 'ddpg': no reward shaping means eta = 0, the config sets eta = 0.5"),
        ({"algo": "rrs-sddpg", "eta": 0}, "algorithm 'rrs-sddpg': reward shaping needs eta > 0"),
        ({"algo": "rper-sddpg", "replay": {"kind": "per"}}, 'it replays with replay.kind = "rper"'),
        ({"agent": {"history": 5}}, "the h-history belongs to pom-sddpg"),
        ({"replay": {"kind": "lifo"}}, "replay.kind = 'lifo' is not valid; choose one of uniform, per, rper"),
        ({"replay": {"priority": "score"}}, "choose one of rank, inverse-score"),
        ({"agent": {"batch_size": 2.5}}, "config key agent.batch_size must be int, got 2.5"),
        ({"agent": {"tau": 0}}, "agent.tau must be in (0, 1], got 0.0"),
        ({"agent": {"actor_reg_weights": [1, "x"]}}, "config key agent.actor_reg_weights[1] must be float, got 'x'"),
        ({"agent": {"actor_reg_weights": [1, -2]}}, "agent.actor_reg_weights must be >= 0, got (1.0, -2.0)"),
        ({"agent": {"actor_reg_weights": [1, 2]}}, "factors on agent.actor_reg, which is 0: set actor_reg > 0"),
        ({"replay": {"n_step": 0}}, "replay.n_step must be >= 1 (rewards per TD target; 1 = one-step), got 0"),
        ({"agent": {"noise_weights": [1, -0.5]}}, "agent.noise_weights must be >= 0, got (1.0, -0.5)"),
        ({"agent": {"twin_critics": True, "target_min_weight": 1.5}}, "target_min_weight must be in [0, 1], got 1.5"),
        ({"agent": {"target_min_weight": 0.5}}, "mixes the minimum and mean of twin critics: set twin_critics = true"),
        ({"train": 3}, "config key train must be a table [train], got 3"),
        ({"algos": {"td3": {"eta": 1}}}, "[algos.td3] names no algorithm; valid: ddpg, rrs-sddpg"),
        ({"algos": {"ddpg": 3}}, "algos.ddpg must be a table [algos.ddpg], got 3"),
        ({"algos": {"ddpg": {"algo": "pom-sddpg"}}}, "[algos.ddpg] cannot set algo or algos"),
        ({"algos": [1]}, "config key algos must be a table of [algos.NAME] tables"),
        ({"algos": {"ddpg": {"replay": {"n_stp": 5}}}}, "unknown config key(s) n_stp in [replay]"),
    ],
)
def test_bad_configs_are_refused_with_the_fix(values, message):
    with pytest.raises(AgentConfigError) as error:
        config_from_dict(values)
    assert message in str(error.value)


def test_toml_file_and_command_line_overrides(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text('algo = "rper-sddpg"\nseed = 3\n[replay]\nk1 = 2\nscore_norm = "printed"\n')
    cfg = load_config(path, seed=7)
    assert (cfg.algo, cfg.seed, cfg.replay.k1, cfg.replay.score_norm) == ("rper-sddpg", 7, 2.0, "printed")
    assert cfg.replay.alpha == 0.7  # the preset's default survives a partial [replay] table
    path.write_text("seed = [")
    with pytest.raises(AgentConfigError, match="is not valid TOML"):
        load_config(path)


def test_per_algorithm_tables_apply_to_their_algorithm_only(tmp_path):
    path = tmp_path / "shared.toml"
    path.write_text(
        "[replay]\nn_step = 3\nalpha = 0.5\n"
        "[algos.rrs-sddpg.replay]\nn_step = 5\n"
        "[algos.rper-sddpg]\nseed = 4\n[algos.rper-sddpg.replay]\nalpha = 0.9\n"
    )
    rrs, ddpg = load_config(path, algo="rrs-sddpg"), load_config(path, algo="ddpg")
    assert (rrs.replay.n_step, rrs.replay.alpha, ddpg.replay.n_step) == (5, 0.5, 3)
    rper = load_config(path, algo="rper-sddpg")
    # preset < shared file values < [algos.NAME] < command line
    assert (rper.replay.kind, rper.replay.alpha, rper.replay.n_step, rper.seed) == ("rper", 0.9, 3, 4)
    assert load_config(path, algo="rper-sddpg", seed=7).seed == 7


def test_cli_reports_config_errors_without_a_traceback(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("[agent]\nlayers = 3\n")
    assert main(["train", "--config", str(path), "--out", str(tmp_path / "run")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("pomsrl train: error: ") and "unknown config key(s) layers in [agent]" in err
    assert main(["train", "--resume", str(tmp_path / "run"), "--seed", "3"]) == 1
    assert "drop --seed" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("env_id", "message"),
    [
        ("Nope-v0", "env.id 'Nope-v0' could not be made"),
        ("no_such_module:Foo-v0", "env.id 'no_such_module:Foo-v0' could not be made"),
        ("CartPole-v1", "has action space Discrete(2); DDPG needs a Box"),
    ],
)
def test_unusable_environments_are_refused(env_id, message):
    from pomsrl.agents.config import EnvConfig
    from pomsrl.agents.gym_setup import make_env

    with pytest.raises(AgentConfigError) as error:
        make_env(EnvConfig(id=env_id))
    assert message in str(error.value)
