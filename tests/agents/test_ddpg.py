"""DDPG pieces: soft update math, one update against a hand-written computation, noise."""

import copy

import numpy as np
import pytest
import torch

from pomsrl.agents.config import AgentConfig
from pomsrl.agents.ddpg import DDPG
from pomsrl.agents.errors import AgentConfigError, CheckpointError
from pomsrl.agents.networks import Actor, Critics, input_statistics, soft_update
from pomsrl.agents.noise import GaussianNoise, OrnsteinUhlenbeckNoise, per_action_sigma
from pomsrl.agents.optim import Adam
from pomsrl.agents.replay import ReplaySample


def test_soft_update_is_polyak_averaging():
    torch.manual_seed(0)
    source, target = torch.nn.Linear(4, 3), torch.nn.Linear(4, 3)
    before = [p.detach().clone() for p in target.parameters()]
    soft_update(list(target.parameters()), list(source.parameters()), 0.1)
    for old, new, src in zip(before, target.parameters(), source.parameters()):
        torch.testing.assert_close(new, 0.1 * src + 0.9 * old)
    soft_update(list(target.parameters()), list(source.parameters()), 1.0)
    for new, src in zip(target.parameters(), source.parameters()):
        torch.testing.assert_close(new, src)


def _batch(rng, n, obs_dim, action_dim):
    f = lambda *shape: rng.standard_normal(shape).astype(np.float32)
    return ReplaySample(
        f(n, obs_dim),
        np.tanh(f(n, action_dim)),
        f(n),
        f(n, obs_dim),
        (rng.random(n) < 0.3).astype(np.float32),
        f(n),
        np.arange(n),
        rng.random(n).astype(np.float32),
    )


def test_one_update_matches_a_hand_written_ddpg_step():
    torch.manual_seed(1)
    cfg = AgentConfig(actor_hidden=(8,), critic_hidden=(8,), gamma=0.9, tau=0.05, actor_lr=1e-2, critic_lr=1e-2)
    agent = DDPG(3, 2, cfg)
    reference = copy.deepcopy(agent)
    batch = _batch(np.random.default_rng(0), 16, 3, 2)
    result = agent.update(batch)

    t = {k: torch.from_numpy(v) for k, v in batch._asdict().items() if k not in ("indices", "discounts")}
    next_q = reference.critic_targets.first(t["next_observations"], reference.actor_target(t["next_observations"]))
    y = t["rewards"] + 0.9 * (1 - t["terminated"]) * next_q.detach()
    q = reference.critics.first(t["observations"], t["actions"])
    critic_loss = (t["weights"] * (q - y) ** 2).mean()
    np.testing.assert_allclose(result.td_errors, (q - y).detach().numpy(), rtol=1e-5, atol=1e-6)
    assert result.critic_loss.item() == pytest.approx(critic_loss.item(), rel=1e-5)
    # The critic moved by one Adam step: its first step is lr * sign(grad) for every weight.
    critic_loss.backward()
    for p_new, p_old in zip(agent.critics.parameters(), reference.critics.parameters()):
        expected = p_old - 1e-2 * torch.sign(p_old.grad)
        torch.testing.assert_close(p_new, expected, atol=1e-6, rtol=1e-4)
    # Targets moved towards the updated networks by tau.
    for target, old, new in zip(
        agent.critic_targets.parameters(), reference.critic_targets.parameters(), agent.critics.parameters()
    ):
        torch.testing.assert_close(target, 0.05 * new + 0.95 * old)


def test_n_step_batches_bootstrap_with_their_own_discounts():
    torch.manual_seed(1)
    agent = DDPG(3, 2, AgentConfig(actor_hidden=(8,), critic_hidden=(8,), gamma=0.9))
    reference = copy.deepcopy(agent)
    batch = _batch(np.random.default_rng(0), 16, 3, 2)
    discounts = (0.9 ** np.random.default_rng(1).integers(1, 4, 16)).astype(np.float32)  # m = 1..3 steps
    result = agent.update(batch._replace(discounts=discounts))
    t = {k: torch.from_numpy(v) for k, v in batch._asdict().items() if k not in ("indices", "discounts")}
    next_q = reference.critic_targets.first(t["next_observations"], reference.actor_target(t["next_observations"]))
    y = t["rewards"] + torch.from_numpy(discounts) * (1 - t["terminated"]) * next_q
    q = reference.critics.first(t["observations"], t["actions"])
    np.testing.assert_allclose(result.td_errors, (q - y).detach().numpy(), rtol=1e-5, atol=1e-6)


def test_stacked_critics_are_independent_mlps():
    """Each member of Critics computes its own MLP on its own slice of the stacked weights."""
    torch.manual_seed(2)
    critics = Critics(5, 2, (7, 6), count=3)
    obs, action = torch.randn(11, 5), torch.randn(11, 2)
    q = critics(obs, action)
    assert q.shape == (3, 11)
    for i in range(3):
        x = torch.cat([obs, action], dim=1)
        for layer, (w, b) in enumerate(zip(critics.weights, critics.biases)):
            x = torch.nn.functional.linear(x, w[i].T, b[i, 0])
            x = x.relu() if layer < 2 else x
        torch.testing.assert_close(q[i], x.squeeze(1))
    torch.testing.assert_close(critics.first(obs, action), q[0])
    # Initialised as nn.Linear: uniform within +-1/sqrt(fan_in), and the members differ.
    assert critics.weights[0].abs().max() <= 7**-0.5 and critics.weights[1].abs().max() <= 7**-0.5
    assert not torch.equal(critics.weights[0][0], critics.weights[0][1])


def test_copies_and_loaded_weights_are_what_the_networks_compute_with():
    """The networks keep their layers in plain lists too: a deep copy and load_state_dict must reach them."""
    torch.manual_seed(4)
    obs, action = torch.randn(6, 5), torch.randn(6, 2)
    for make, call in (
        (lambda: Actor(5, 2, (7,)), lambda net: net(obs)),
        (lambda: Critics(5, 2, (7,), 2), lambda net: net(obs, action)),
    ):
        net, other = make(), make()
        copied = copy.deepcopy(net)
        before = call(copied).detach().clone()
        with torch.no_grad():
            for p in net.parameters():
                p.add_(1.0)
        torch.testing.assert_close(call(copied), before)  # the copy has its own tensors
        other.load_state_dict(net.state_dict())
        torch.testing.assert_close(call(other), call(net))


def test_input_statistics_standardise_what_the_networks_see_and_travel_with_the_policy():
    torch.manual_seed(6)
    states = np.random.default_rng(0).normal([3.0, -1.0], [2.0, 0.0], size=(500, 2))  # 2nd feature constant
    mean, std = input_statistics(states, history=2)
    np.testing.assert_allclose(mean.numpy(), np.tile(states.mean(axis=0), 2), rtol=1e-5, atol=1e-6)
    assert std[1] == std[3] == pytest.approx(1e-3)  # floored, not 0
    cfg = AgentConfig(actor_hidden=(8,), critic_hidden=(8,), twin_critics=True)
    agent = DDPG(4, 1, cfg)
    obs = np.random.default_rng(1).normal(size=(5, 4)).astype(np.float32)
    agent.set_input_statistics(mean, std)
    with torch.no_grad():
        expected = agent.actor((torch.from_numpy(obs) - mean) / std).numpy()
    np.testing.assert_allclose(agent.act(obs), expected, rtol=1e-6)
    # The critic regresses on standardised states too: its TD errors are those of the standardised batch.
    batch = _batch(np.random.default_rng(2), 16, 4, 1)
    reference = copy.deepcopy(agent)
    plain = copy.deepcopy(agent)
    plain.set_input_statistics(torch.zeros(4), torch.ones(4))
    standardised = batch._replace(
        observations=((batch.observations - mean.numpy()) / std.numpy()).astype(np.float32),
        next_observations=((batch.next_observations - mean.numpy()) / std.numpy()).astype(np.float32),
    )
    np.testing.assert_allclose(reference.update(batch).td_errors, plain.update(standardised).td_errors, rtol=1e-5)
    # best.pt carries the statistics; a 0.2.0 policy (actor only) acts on raw observations.
    fresh = DDPG(4, 1, cfg)
    fresh.load_policy(agent.policy_state())
    np.testing.assert_array_equal(fresh.act(obs), agent.act(obs))
    fresh.load_policy({"actor": agent.actor.state_dict()})
    with torch.no_grad():
        np.testing.assert_allclose(fresh.act(obs), agent.actor(torch.from_numpy(obs)).numpy(), rtol=1e-6)


def test_actor_penalty_weights_each_action_by_its_factor():
    """actor_loss = -Q_1(s, mu(s)).mean() + mean over batch and actions of actor_reg * factor * z^2."""
    torch.manual_seed(5)
    cfg = AgentConfig(actor_hidden=(8,), critic_hidden=(8,), actor_reg=0.5, actor_reg_weights=(0.0, 4.0))
    agent = DDPG(3, 2, cfg)
    batch = _batch(np.random.default_rng(1), 16, 3, 2)
    obs = torch.from_numpy(batch.observations)
    z = agent.actor.pre_activation(obs).detach()
    result = agent.update(batch)  # the actor's step comes after the critic's, on the updated critic
    q = agent.critics.first(obs, torch.tanh(z)).detach()
    expected = -q.mean() + (z[:, 1].square() * 2.0).mean() / 2
    assert result.actor_loss is not None
    assert result.actor_loss.item() == pytest.approx(expected.item(), rel=1e-5)
    with pytest.raises(AgentConfigError, match="has 2 values but the environment has 3 actions"):
        DDPG(3, 3, cfg)


@pytest.mark.parametrize("weight", [1.0, 0.25])
def test_the_twin_target_mixes_minimum_and_mean_by_target_min_weight(weight):
    """y = r * scale + gamma (1 - done) (w min_i Q'_i + (1 - w) mean_i Q'_i), seen in the TD error."""
    torch.manual_seed(7)
    cfg = AgentConfig(
        actor_hidden=(8,), critic_hidden=(8,), twin_critics=True, target_min_weight=weight, reward_scale=0.5
    )
    agent = DDPG(3, 2, cfg)
    batch = _batch(np.random.default_rng(3), 32, 3, 2)
    obs, next_obs = torch.from_numpy(batch.observations), torch.from_numpy(batch.next_observations)
    with torch.no_grad():
        target_qs = agent.critic_targets(next_obs, agent.actor_target(next_obs))
        assert not torch.equal(target_qs[0], target_qs[1])  # the mix differs from the minimum
        mixed = weight * target_qs.min(dim=0).values + (1 - weight) * target_qs.mean(dim=0)
        y = torch.from_numpy(batch.rewards) * 0.5 + cfg.gamma * (1 - torch.from_numpy(batch.terminated)) * mixed
        expected = (agent.critics(obs, torch.from_numpy(batch.actions)) - y)[0]
    np.testing.assert_allclose(agent.update(batch).td_errors, expected.numpy(), rtol=1e-5, atol=1e-6)


def test_adam_matches_torch_adam():
    """Our fused Adam and torch.optim.Adam take the same steps on the same gradients."""
    torch.manual_seed(3)
    ours_params = [torch.randn(4, 3, requires_grad=True), torch.randn(3, requires_grad=True)]
    torch_params = [p.detach().clone().requires_grad_(True) for p in ours_params]
    ours, reference = Adam(ours_params, lr=3e-3), torch.optim.Adam(torch_params, lr=3e-3)
    for step in range(50):
        gradients = [torch.randn_like(p) * (1 + step) for p in ours_params]
        for optimiser, params in ((ours, ours_params), (reference, torch_params)):
            optimiser.zero_grad()
            for p, g in zip(params, gradients):
                p.grad = g.clone()
            optimiser.step()
    for mine, theirs in zip(ours_params, torch_params):
        torch.testing.assert_close(mine, theirs, rtol=1e-5, atol=1e-6)
    restored = Adam([p.detach().clone() for p in ours_params], lr=3e-3)
    restored.load_state_dict(ours.state_dict())
    assert restored.steps.item() == 50
    with pytest.raises(RuntimeError, match="no gradient"):
        restored.step()


def test_a_checkpoint_with_separate_critics_is_refused_with_a_reason():
    agent = DDPG(3, 2, AgentConfig(actor_hidden=(8,), critic_hidden=(8,), twin_critics=True))
    state = agent.state_dict()
    state["critics"] = {"0.net.0.weight": torch.zeros(8, 5), "1.net.0.weight": torch.zeros(8, 5)}
    with pytest.raises(CheckpointError, match="separate networks.*cannot resume.*pomsrl evaluate"):
        agent.load_state_dict(state)


def test_noise_statistics_and_reset():
    gaussian = GaussianNoise(2, 0.3, seed=0, n=3)
    draws = np.array([gaussian() for _ in range(5000)])
    assert draws.shape == (5000, 3, 2)
    assert draws.std(axis=0) == pytest.approx(np.full((3, 2), 0.3), rel=0.05)
    ou = OrnsteinUhlenbeckNoise(1, 0.2, seed=0, n=2, theta=0.5, dt=0.1)
    xs = np.array([ou()[0, 0] for _ in range(20000)])
    # Stationary variance of the Euler-discretised OU process: sigma^2 dt / (1 - (1 - theta dt)^2).
    stationary = 0.2**2 * 0.1 / (1 - (1 - 0.05) ** 2)
    assert xs[1000:].var() == pytest.approx(stationary, rel=0.1)
    ou.reset(1)
    assert np.all(ou.x[1] == 0) and np.all(ou.x[0] != 0)  # one environment's new episode only


def test_per_action_noise_weights_scale_each_action_and_are_counted():
    sigma = per_action_sigma(0.2, (1.0, 0.1), action_dim=2)
    gaussian = GaussianNoise(2, sigma, seed=0, n=1)
    draws = np.array([gaussian()[0] for _ in range(5000)])
    assert draws.std(axis=0) == pytest.approx([0.2, 0.02], rel=0.05)
    ou = OrnsteinUhlenbeckNoise(2, sigma, seed=0, theta=0.5, dt=0.1)
    xs = np.array([ou()[0] for _ in range(20000)])[1000:]
    stationary = 0.1 / (1 - (1 - 0.05) ** 2)  # per unit sigma^2, as above
    assert xs.var(axis=0) == pytest.approx([0.2**2 * stationary, 0.02**2 * stationary], rel=0.1)
    assert per_action_sigma(0.2, (), action_dim=2) == 0.2  # no weights: one sigma, as before
    with pytest.raises(AgentConfigError, match="noise_weights has 3 values but the environment has 2 actions"):
        per_action_sigma(0.2, (1.0, 1.0, 1.0), action_dim=2)
