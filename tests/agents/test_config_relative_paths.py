"""A training config names its scenario relative to the config file, not the shell."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from pomsrl.agents.config import load_config
from pomsrl.agents.gym_setup import make_env
from pomsrl.carfollowing import DEFAULT_SCENARIO
from pomsrl.carfollowing.errors import CarFollowingError

CONFIG = """
algo = "ddpg"

[env]
id = "pomsrl.carfollowing:pomsrl/CarFollowing-v0"
kwargs = {{ scenario = "{scenario}", spec = "default" }}
"""


@pytest.fixture
def project(tmp_path: Path, monkeypatch) -> Path:
    """A config and its scenario in ``tmp/project/``, and the shell somewhere else."""
    folder = tmp_path / "project"
    folder.mkdir()
    shutil.copy(DEFAULT_SCENARIO, folder / "my_scenario.toml")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    return folder


def test_a_relative_scenario_is_found_next_to_the_config(project) -> None:
    config = project / "train.toml"
    config.write_text(CONFIG.format(scenario="my_scenario.toml"))
    cfg = load_config(config)
    assert cfg.env.kwargs["scenario"] == str(project / "my_scenario.toml")
    assert cfg.env.kwargs["spec"] == "default"  # not a file name: untouched
    env = make_env(cfg.env)
    try:
        assert env.unwrapped.scenario.path == project / "my_scenario.toml"
    finally:
        env.close()


def test_a_missing_scenario_says_where_it_looked(project) -> None:
    config = project / "train.toml"
    config.write_text(CONFIG.format(scenario="typo.toml"))
    with pytest.raises(CarFollowingError, match=rf"no such file \(looked for {project / 'typo.toml'}\)"):
        make_env(load_config(config).env)


def test_a_shipped_scenario_name_is_left_to_the_environment(project) -> None:
    config = project / "train.toml"
    config.write_text(CONFIG.format(scenario="car_following"))
    assert load_config(config).env.kwargs["scenario"] == "car_following"
