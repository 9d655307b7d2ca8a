"""The history encoders (agent.history_encoder): each against a computation written out state by state.

"conv" is a strided temporal convolution and "pool" block means, both written in
``agents/networks.py`` as batched matrix products and reshapes; here they are recomputed with
explicit loops over windows and states. "dense" must stay what it was: its keys and shapes are
those of the shipped policy, and no encoder parameters appear.
"""

import dataclasses

import numpy as np
import pytest
import torch
from agent_helpers import tiny

from pomsrl.agents.choices import HISTORY_ENCODERS
from pomsrl.agents.config import AgentConfig, config_from_dict, config_to_dict
from pomsrl.agents.ddpg import DDPG
from pomsrl.agents.errors import AgentConfigError
from pomsrl.agents.networks import HistoryPooling, HistoryWindows
from pomsrl.agents.replay import ReplaySample
from pomsrl.agents.training import load_agent, train
from pomsrl.carfollowing.defaults import policy_folder


def _padded_states(obs: torch.Tensor, h: int, d: int, length: int) -> list[list[torch.Tensor]]:
    """Per observation, its h states oldest first with the oldest repeated in front up to ``length`` states."""
    rows = []
    for row in obs:
        states = [row[i * d : (i + 1) * d] for i in range(h)]
        rows.append([states[0]] * (length - h) + states)
    return rows


def _reference_windows(obs: torch.Tensor, layout: HistoryWindows) -> list[list[torch.Tensor]]:
    """Per observation, the flattened windows: ``kernel`` states starting every ``stride``, the last ending at s_t."""
    h, d, k, s = layout.history, layout.state_dim, layout.kernel, layout.stride
    count = 1 + max(0, -(-(h - k) // s))
    rows = _padded_states(obs, h, d, k + (count - 1) * s)
    return [[torch.cat(states[j * s : j * s + k]) for j in range(count)] for states in rows]


def _obs(batch: int, h: int, d: int, seed: int = 0) -> torch.Tensor:
    return torch.from_numpy(np.random.default_rng(seed).normal(size=(batch, h * d)).astype(np.float32))


@pytest.mark.parametrize("h", [41, 17, 9, 4, 2])  # 41 and 17 tile exactly; the others are padded in front
def test_windows_are_the_kernel_states_every_stride_ending_at_the_newest(h):
    d = 3
    layout = HistoryWindows(h, d)
    obs = _obs(5, h, d)
    windows, newest = layout.split(layout.prepare(obs))
    expected = _reference_windows(obs, layout)
    assert layout.windows == len(expected[0])
    torch.testing.assert_close(windows, torch.stack([w for row in expected for w in row]), rtol=0, atol=0)
    torch.testing.assert_close(newest, obs[:, -d:], rtol=0, atol=0)
    if h == 41:  # the shipped task's h: 5 windows of 9 states, neighbours sharing one, nothing padded
        assert (layout.windows, layout.pad, layout.width, layout.features) == (5, 0, 5 * 9 * d, 5 * 16 + d)


def _actor_reference(actor, obs: torch.Tensor) -> torch.Tensor:
    """mu(s^h) of a "conv" actor, one window and one observation at a time."""
    layout = actor.windows
    w, b = actor.encoder.weight, actor.encoder.bias
    outputs = []
    for row, windows in zip(obs, _reference_windows(obs, layout)):
        features = [torch.relu(w @ window + b) for window in windows]
        x = torch.cat([*features, row[-layout.state_dim :]])
        layers = [m for m in actor.net if isinstance(m, torch.nn.Linear)]
        for layer in layers[:-1]:
            x = torch.relu(layer.weight @ x + layer.bias)
        outputs.append(torch.tanh(layers[-1].weight @ x + layers[-1].bias))
    return torch.stack(outputs)


def _critic_reference(critics, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """Q_i(s, a) of "conv" critics, one critic, window and observation at a time: (count, batch)."""
    layout = critics.windows
    values = []
    for i in range(len(critics.encoder_weight)):
        w, b = critics.encoder_weight[i], critics.encoder_bias[i, 0]
        column = []
        for row, a, windows in zip(obs, action, _reference_windows(obs, layout)):
            features = [torch.relu(window @ w + b) for window in windows]
            x = torch.cat([*features, row[-layout.state_dim :], a])
            for j, (weight, bias) in enumerate(zip(critics.weights, critics.biases)):
                x = x @ weight[i] + bias[i, 0]
                if j < len(critics.weights) - 1:
                    x = torch.relu(x)
            column.append(x[0])
        values.append(torch.stack(column))
    return torch.stack(values)


@pytest.mark.parametrize("h", [41, 3])
def test_conv_actor_and_critics_equal_the_windows_written_out(h):
    torch.manual_seed(0)
    d, actions = 4, 2
    cfg = AgentConfig(actor_hidden=(16, 8), critic_hidden=(16, 8), twin_critics=True, history=h, history_encoder="conv")
    agent = DDPG(h * d, actions, cfg)
    obs = _obs(6, h, d)
    action = torch.from_numpy(np.random.default_rng(1).uniform(-1, 1, (6, actions)).astype(np.float32))
    prepared = agent.inputs(obs)
    with torch.no_grad():
        torch.testing.assert_close(agent.actor(prepared), _actor_reference(agent.actor, obs))
        expected_q = _critic_reference(agent.critics, obs, action)
        torch.testing.assert_close(agent.critics(prepared, action), expected_q)
        torch.testing.assert_close(agent.critics.first(prepared, action), expected_q[0])
    expected_action = _actor_reference(agent.actor, obs[:1])[0].detach().numpy()
    np.testing.assert_allclose(agent.act(obs[0].numpy()), expected_action, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("h", [41, 10, 3, 2])  # 41: 40 older states in 10 blocks; 10 and 3: padded; 2: one block
def test_pool_is_the_mean_of_each_block_of_older_states_then_the_newest(h):
    d = 3
    layout = HistoryPooling(h, d)
    obs = _obs(4, h, d)
    blocks = -(-(h - 1) // 4)
    expected = []
    for row, states in zip(obs, _padded_states(obs, h, d, 4 * blocks + 1)):
        means = [sum(states[4 * j : 4 * j + 4]) / 4 for j in range(blocks)]
        expected.append(torch.cat([*means, row[-d:]]))
    torch.testing.assert_close(layout.prepare(obs), torch.stack(expected))
    assert layout.width == (blocks + 1) * d


def test_pool_networks_are_plain_mlps_on_the_pooled_input():
    torch.manual_seed(0)
    h, d = 41, 8
    cfg = AgentConfig(actor_hidden=(16,), critic_hidden=(16,), history=h, history_encoder="pool")
    agent = DDPG(h * d, 2, cfg)
    assert agent.actor.net[0].in_features == 11 * d and agent.critics.weights[0].shape[1] == 11 * d + 2
    assert set(agent.actor.state_dict()) == {"net.0.weight", "net.0.bias", "net.2.weight", "net.2.bias"}
    obs = _obs(3, h, d)
    with torch.no_grad():
        torch.testing.assert_close(agent.actor(agent.inputs(obs)), agent.actor(HistoryPooling(h, d).prepare(obs)))


def test_conv_adds_encoder_keys_and_dense_keeps_todays_exactly():
    shipped = torch.load(policy_folder("pom-sddpg") / "best.pt", weights_only=True)
    shipped_shapes = {key: tuple(value.shape) for key, value in shipped["actor"].items()}
    h, d = 41, 8
    base = AgentConfig(actor_hidden=(64, 64), critic_hidden=(64, 64), twin_critics=True, history=h)
    dense = DDPG(h * d, 2, base)
    assert {key: tuple(value.shape) for key, value in dense.actor.state_dict().items()} == shipped_shapes
    assert list(dense.critics.state_dict()) == [f"{kind}.{i}" for kind in ("weights", "biases") for i in range(3)]
    assert dense.encoding is None and dense.actor.windows is None and dense.critics.windows is None
    conv = DDPG(h * d, 2, dataclasses.replace(base, history_encoder="conv"))
    assert set(conv.actor.state_dict()) == set(shipped_shapes) | {"encoder.weight", "encoder.bias"}
    assert set(conv.critics.state_dict()) == set(dense.critics.state_dict()) | {"encoder_weight", "encoder_bias"}
    assert conv.critics.state_dict()["encoder_weight"].shape == (2, 9 * d, 16)  # stacked (count, fan_in, fan_out)
    with pytest.raises(RuntimeError):  # a "conv" policy is no "dense" one: refused by torch, not misread
        dense.load_policy(conv.policy_state())


def test_dense_builds_the_same_networks_from_the_same_seed_as_before():
    """The dense path draws its parameters in today's order: the same values as a plain MLP built alike."""
    torch.manual_seed(3)
    agent = DDPG(12, 2, AgentConfig(actor_hidden=(8,), critic_hidden=(8,), twin_critics=True))
    torch.manual_seed(3)
    actor = torch.nn.Sequential(torch.nn.Linear(12, 8), torch.nn.ReLU(), torch.nn.Linear(8, 2))
    weights, biases = [], []
    for fan_in, fan_out in ((14, 8), (8, 1)):
        bound = fan_in**-0.5
        weights.append(torch.empty(2, fan_in, fan_out).uniform_(-bound, bound))
        biases.append(torch.empty(2, 1, fan_out).uniform_(-bound, bound))
    for got, want in zip(agent.actor.state_dict().values(), actor.state_dict().values()):
        torch.testing.assert_close(got, want, rtol=0, atol=0)
    for got, want in zip(agent.critics.state_dict().values(), [*weights, *biases]):
        torch.testing.assert_close(got, want, rtol=0, atol=0)


@pytest.mark.parametrize("encoder", ["conv", "pool"])
def test_an_update_with_an_encoder_moves_every_parameter_and_keeps_losses_finite(encoder):
    torch.manual_seed(0)
    h, d = 41, 8
    cfg = AgentConfig(
        actor_hidden=(16,), critic_hidden=(16,), twin_critics=True, history=h, history_encoder=encoder, batch_size=32
    )
    agent = DDPG(h * d, 2, cfg)
    before = [p.detach().clone() for p in [*agent.actor_parameters, *agent.critic_parameters]]
    rng = np.random.default_rng(0)
    f = lambda *shape: rng.normal(size=shape).astype(np.float32)
    batch = ReplaySample(
        f(32, h * d),
        np.tanh(f(32, 2)),
        f(32),
        f(32, h * d),
        np.zeros(32, np.float32),
        f(32),
        np.arange(32),
        np.ones(32, np.float32),
    )
    result = agent.update(batch)
    assert np.isfinite(result.critic_loss.item()) and np.isfinite(result.actor_loss.item())
    after = [*agent.actor_parameters, *agent.critic_parameters]
    assert all(not torch.equal(a, b) for a, b in zip(before, after))  # the encoders learn too


def test_config_field_round_trips_and_unknown_values_list_the_choices():
    assert AgentConfig().history_encoder == "dense"
    for encoder in HISTORY_ENCODERS:
        cfg = config_from_dict({"algo": "pom-sddpg", "agent": {"history_encoder": encoder}})
        assert cfg.agent.history_encoder == encoder
        assert config_from_dict(config_to_dict(cfg)) == cfg
    listed = "agent.history_encoder = 'lstm' is not valid; choose one of dense, conv, pool"
    with pytest.raises(AgentConfigError, match=listed):
        config_from_dict({"algo": "pom-sddpg", "agent": {"history_encoder": "lstm"}})
    with pytest.raises(AgentConfigError, match='with agent.history = 1 use "dense"'):
        config_from_dict({"algo": "pom-sddpg", "agent": {"history": 1, "history_encoder": "pool"}})
    with pytest.raises(AgentConfigError, match="history_encoder = 'conv' needs h"):
        DDPG(41 * 8, 2, AgentConfig(history=0, history_encoder="conv"))  # h from the spec, not passed
    assert DDPG(41 * 8, 2, AgentConfig(history=0, history_encoder="conv"), history=41).encoding.windows == 5


@pytest.mark.parametrize("encoder", ["conv", "pool"])
def test_pom_sddpg_trains_evaluates_and_reloads_with_an_encoder(tmp_path, encoder):
    cfg = tiny("pom-sddpg", agent={"history": 3, "history_encoder": encoder}, train={"total_steps": 400})
    result = train(cfg, tmp_path / "run")
    assert result.updates == 300 and np.isfinite(result.evaluation["return_mean"])
    trainer = load_agent(tmp_path / "run")
    try:
        assert trainer.cfg.agent.history_encoder == encoder and trainer.agent.encoding is not None
        obs = np.zeros((2, trainer.obs_dim), np.float32)
        assert trainer.agent.act(obs).shape == (2, trainer.action_dim)
    finally:
        trainer.close()


def test_an_encoder_takes_h_from_the_spec_when_the_config_leaves_it_to_the_spec(tmp_path):
    # agent.history = 0: h is the spec's horizon + 1 (PendulumRho states a 2-step horizon: h = 3)
    cfg = tiny("pom-sddpg", agent={"history": 0, "history_encoder": "pool"}, train={"total_steps": 300})
    result = train(cfg, tmp_path / "run")
    assert np.isfinite(result.evaluation["return_mean"])
    trainer = load_agent(tmp_path / "run")
    try:
        assert trainer.history == 3 and trainer.agent.encoding is not None
    finally:
        trainer.close()
