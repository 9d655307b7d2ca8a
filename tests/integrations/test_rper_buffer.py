"""RPER as a Stable-Baselines3 replay buffer: its draws follow the rank formula, its TD errors the
TD3 target, and TD3 trains with it on a monitored task."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
import torch as th
from stable_baselines3 import TD3

import pomsrl.tasks  # noqa: F401 (registers pomsrl/Task-v0)
from pomsrl.integrations import RobustnessMonitor
from pomsrl.integrations.sb3 import RobustnessPrioritizedReplayBuffer

SPEC = "historically[0, 0.2](scale[2.4](x < 2.4) and scale[2.4](x > -2.4) and scale[0.2](theta < 0.2))"


def _model(**buffer: float) -> TD3:
    env = RobustnessMonitor(gymnasium.make("CartPole-v1"), SPEC, signals={"x": 0, "theta": 2}, dt=0.02)
    env = _Continuous(env)
    model = TD3(
        "MlpPolicy", env, seed=0, verbose=0, learning_starts=50, policy_kwargs={"net_arch": [8]}, gamma=0.5,
        replay_buffer_class=RobustnessPrioritizedReplayBuffer, replay_buffer_kwargs=buffer,
    )  # fmt: skip
    model.replay_buffer.attach(model)
    return model


class _Continuous(gymnasium.ActionWrapper):
    """CartPole-v1 with one action in [-1, 1]: its sign picks the push."""

    def __init__(self, env: gymnasium.Env) -> None:
        super().__init__(env)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def action(self, action: np.ndarray) -> int:
        return int(action[0] > 0)


def _fill(model: TD3, n: int) -> RobustnessPrioritizedReplayBuffer:
    model.learn(total_timesteps=n)  # below learning_starts: stores, never samples
    buffer = model.replay_buffer
    assert isinstance(buffer, RobustnessPrioritizedReplayBuffer) and buffer.pos == n
    return buffer


def test_draws_follow_the_rank_of_the_robustness_score():
    """Score on rho alone (k1 = k2 = 0), no importance correction (beta = 0 for good): P(rank r) is
    r^-alpha / sum; the transition of highest rho is drawn most, in the formula's share."""
    model = _model(k1=0.0, k2=0.0, k3=1.0, alpha=1.0, beta0=0.0, beta_steps=10**9, resort_every=10**9)
    buffer = _fill(model, 40)
    buffer.td_abs[:40] = 1.0  # as if every one were replayed: no fresh transition ranks first
    buffer._resort()
    th.manual_seed(0)
    np.random.seed(0)
    counts = np.zeros(40)
    for _ in range(400):
        slots = np.divmod(buffer._order(), 1)[0]
        assert list(slots) == list(np.argsort(-buffer.rho[:40, 0], kind="stable"))
        batch = buffer.sample(64)
        stored = buffer.observations[:40, 0]
        for observation in batch.observations.numpy():
            counts[np.flatnonzero((stored == observation).all(axis=1))[0]] += 1
    expected = 1.0 / np.arange(1, 41)
    expected /= expected.sum()
    by_rank = counts[np.argsort(-buffer.rho[:40, 0], kind="stable")] / counts.sum()
    assert np.abs(by_rank - expected).max() < 0.01  # 25 600 draws: the standard error is <= 0.003
    assert by_rank[0] > 4 * by_rank[-1]


def test_the_importance_correction_flattens_the_draws_to_uniform_at_beta_one():
    """alpha = 1, beta = 1: P(i)^(1 - beta) is flat, every stored transition as likely."""
    model = _model(k1=0.0, k2=0.0, k3=1.0, alpha=1.0, beta0=1.0)
    buffer = _fill(model, 40)
    buffer.td_abs[:40] = 1.0
    np.random.seed(1)
    stored = buffer.observations[:40, 0]
    counts = np.zeros(40)
    for _ in range(200):
        for observation in buffer.sample(64).observations.numpy():
            counts[np.flatnonzero((stored == observation).all(axis=1))[0]] += 1
    assert buffer.beta == 1.0
    assert np.abs(counts / counts.sum() - 1 / 40).max() < 0.006  # 12 800 draws: standard error 0.0014


def test_td_errors_are_the_td3_target_minus_the_first_critic():
    model = _model()
    buffer = _fill(model, 40)
    samples = buffer.sample(16)
    with th.no_grad():
        next_actions = model.actor_target(samples.next_observations)
        twins = [q(th.cat([samples.next_observations, next_actions], dim=1)) for q in model.critic_target.q_networks]
        target = samples.rewards + (1 - samples.dones) * 0.5 * th.minimum(*twins)
        current = model.critic.q_networks[0](th.cat([samples.observations, samples.actions], dim=1))
    expected = (target - current).flatten().numpy()
    np.testing.assert_allclose(buffer.td_errors(samples), expected, rtol=1e-6, atol=1e-7)
    replayed = np.isfinite(buffer.td_abs[:40, 0])
    assert 0 < replayed.sum() <= 16  # the drawn ones got their |delta|, the others are still unseen


def test_rho_comes_from_info_and_a_missing_one_says_how_to_get_it():
    model = _model()
    buffer = _fill(model, 40)
    assert np.all(buffer.rho[:40, 0] <= 1.0) and len(np.unique(buffer.rho[:40, 0])) > 10
    bare = TD3("MlpPolicy", _Continuous(gymnasium.make("CartPole-v1")), learning_starts=10, verbose=0,
               replay_buffer_class=RobustnessPrioritizedReplayBuffer)  # fmt: skip
    with pytest.raises(KeyError, match=r"info\['rho'\], which the env does not report: wrap it in"):
        bare.learn(total_timesteps=5)


def test_sampling_before_attach_and_a_model_without_target_networks_are_refused():
    model = TD3("MlpPolicy", _Continuous(RobustnessMonitor(gymnasium.make("CartPole-v1"), SPEC,
                signals={"x": 0, "theta": 2}, dt=0.02)), learning_starts=20, verbose=0,
                replay_buffer_class=RobustnessPrioritizedReplayBuffer)  # fmt: skip
    with pytest.raises(RuntimeError, match="attach"):
        model.learn(total_timesteps=30)
    with pytest.raises(TypeError, match="has no actor_target"):
        model.replay_buffer.attach(object())


def test_td3_trains_with_it_on_the_cartpole_task():
    task = gymnasium.make("pomsrl/Task-v0", task="cartpole")
    env = RobustnessMonitor(task, SPEC, {"x": "x", "theta": "theta"}, dt=0.02, eta=1.0, rho_key="rho_shaped")
    model = TD3(
        "MlpPolicy", env, learning_starts=100, seed=0, verbose=0, policy_kwargs={"net_arch": [16]},
        replay_buffer_class=RobustnessPrioritizedReplayBuffer, replay_buffer_kwargs={"rho_key": "rho_shaped"},
    )  # fmt: skip
    model.replay_buffer.attach(model)
    model.learn(total_timesteps=400)
    buffer = model.replay_buffer
    assert buffer.draws == 300 and np.isfinite(buffer.td_abs[:400, 0]).sum() > 100
    env.close()


def test_td3_with_it_trains_on_car_following():
    env = gymnasium.make("pomsrl/Task-v0", task="car_following")  # the task reports its own rho in info
    model = TD3(
        "MlpPolicy", env, learning_starts=100, seed=0, verbose=0, policy_kwargs={"net_arch": [16]},
        replay_buffer_class=RobustnessPrioritizedReplayBuffer,
    )  # fmt: skip
    model.replay_buffer.attach(model)
    model.learn(total_timesteps=300)
    buffer = model.replay_buffer
    assert buffer.draws == 200 and np.isfinite(buffer.rho[:300, 0]).all() and buffer.rho[:300, 0].std() > 0
    env.close()
