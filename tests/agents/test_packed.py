"""PackedDDPG against its oracle, K single DDPG agents fed the same K minibatches, and its member views
against the formats a single DDPG saves."""

import copy
import dataclasses
import platform

import numpy as np
import pytest
import torch

import pomsrl.agents.ddpg as ddpg_module
from pomsrl.agents.checkpoint import load_checkpoint, save_checkpoint
from pomsrl.agents.config import AgentConfig
from pomsrl.agents.ddpg import DDPG
from pomsrl.agents.errors import CheckpointError
from pomsrl.agents.packed import PackedDDPG, member_generator, retain_freed_memory, stack_samples
from pomsrl.agents.replay import ReplaySample

ACTIONS = 2
# The shipped car-following agent's stabilisers (carfollowing/configs/car_following.toml), on
# smaller networks and a small max gradient norm, so that clipping acts (and differently per member).
CFG = AgentConfig(
    actor_hidden=(32, 24),
    critic_hidden=(32, 24),
    actor_lr=1e-3,
    critic_lr=1e-3,
    batch_size=64,
    reward_scale=0.1,
    critic_loss="huber",
    grad_clip=0.15,
    actor_reg=0.01,
    actor_reg_weights=(1.0, 100.0),
    twin_critics=True,
    target_noise=0.0,
    policy_delay=2,
    tau=0.05,
)
REWARD_SCALES = (0.3, 3.0, 30.0)
"""Per member, a factor on its rewards: gradients of very different norms, clipped or not."""
POOL = {"history_encoder": "pool", "history": 0}
"""pom-sddpg with the "pool" history encoder: h from the spec (the trainer's, passed as DDPG's history=)."""
VARIANTS = {"dense": (8, CFG, None), "pool": (328, dataclasses.replace(CFG, **POOL), 41)}
"""obs_dim, config and h of ddpg's dense agent and of pom-sddpg's pool one (h = 41, 8-entry states)."""


def _members(obs_dim, cfg, seeds=(0, 1, 2), history=None):
    members = []
    for seed in seeds:
        torch.manual_seed(seed)
        members.append(DDPG(obs_dim, ACTIONS, cfg, history))
    return members


def _sample(rng, obs_dim, n=64, reward_scale=1.0, n_step=True):
    def floats(*shape):
        return rng.standard_normal(shape).astype(np.float32)

    return ReplaySample(
        floats(n, obs_dim) * 2.0 + 0.5,
        np.tanh(floats(n, ACTIONS)),
        floats(n) * reward_scale,
        floats(n, obs_dim) * 2.0 + 0.5,
        (rng.random(n) < 0.2).astype(np.float32),
        floats(n),
        np.arange(n),
        rng.uniform(0.1, 1.0, n).astype(np.float32),  # PER-style importance weights
        (0.99 ** rng.integers(1, 4, n)).astype(np.float32) if n_step else None,  # m = 1..3 steps
    )


def _assert_close(actual, expected, rtol=1e-5, atol=1e-6, where="state", moments_atol=None):
    """Nested dicts/lists of tensors: same keys, shapes and dtypes, values to tolerance (``moments_atol``:
    for the Adam moments, as a fraction of each tensor's largest entry, if given)."""
    if isinstance(expected, dict):
        assert list(actual) == list(expected), where
        for key in expected:
            _assert_close(actual[key], expected[key], rtol, atol, f"{where}.{key}", moments_atol)
    elif isinstance(expected, list | tuple):
        assert len(actual) == len(expected), where
        for i, (a, e) in enumerate(zip(actual, expected)):
            _assert_close(a, e, rtol, atol, f"{where}[{i}]", moments_atol)
    elif isinstance(expected, torch.Tensor):
        assert isinstance(actual, torch.Tensor), where
        assert (actual.shape, actual.dtype) == (expected.shape, expected.dtype), where
        if moments_atol is not None and ".exp_avg" in where:
            atol = moments_atol * float(expected.abs().max())
        torch.testing.assert_close(actual, expected, rtol=rtol, atol=atol, msg=lambda m: f"{where}: {m}")
    else:
        assert actual == expected, where


def _assert_member_matches(pack, k, single):
    """Member k's full state against its single agent's, to float tolerance.

    Batched float32 kernels round differently in the last bits, and Adam amplifies that where a
    gradient entry is near 0 (its step lr m / sqrt(v) is then ~lr whatever the entry's size): the
    parameters agree to a hundredth of one Adam step (lr = 1e-3), the moments to 2e-5 of their
    largest entry; counts and input statistics exactly.
    """
    _assert_close(pack.member_state_dict(k), single.state_dict(), 1e-5, 1e-5, f"member {k}", moments_atol=2e-5)


def _assert_equal(actual, expected, where="state"):
    _assert_close(actual, expected, rtol=0.0, atol=0.0, where=where)


def _standardise_some(members, obs_dim):
    """Members 1 and 2 standardise their inputs with statistics of their own; member 0 does not."""
    rng = np.random.default_rng(7)
    for member in members[1:]:
        mean = torch.tensor(rng.normal(0.5, 0.3, obs_dim), dtype=torch.float32)
        std = torch.tensor(rng.uniform(1.0, 3.0, obs_dim), dtype=torch.float32)
        member.set_input_statistics(mean, std)


@pytest.mark.parametrize(
    "obs_dim, history, changes",
    [
        (8, None, {}),  # ddpg's input (h = 1)
        (328, None, {"target_min_weight": 0.75}),  # pom-sddpg's h = 41 history, the mixed twin target
        (8, None, {"twin_critics": False, "critic_loss": "mse", "policy_delay": 1, "actor_reg_weights": ()}),
        (328, 41, POOL),  # pom-sddpg's h = 41 history through the "pool" encoder: networks on 88 inputs
    ],
    ids=["h1", "h41-mixed-target", "one-critic-mse", "h41-pool"],
)
def test_each_member_updates_as_its_single_ddpg(obs_dim, history, changes, monkeypatch):
    cfg = dataclasses.replace(CFG, **changes)
    singles = _members(obs_dim, cfg, history=history)
    _standardise_some(singles, obs_dim)
    pack = PackedDDPG.from_members([copy.deepcopy(member) for member in singles])
    if history is not None:  # statistics over the 328 observation entries, networks on the prepared 88
        assert pack.mean.shape == (3, 1, obs_dim) and pack.width == singles[0].encoding.width == 88
        assert pack.actor_parameters[0].shape == (3, 88, CFG.actor_hidden[0])
    calls: list[tuple[int, bool]] = []  # per clip_gradients call of a single agent: its list, whether it scaled

    def recording_clip(parameters, max_norm):
        norm = torch.linalg.vector_norm(torch.stack([p.grad.norm() for p in parameters]))
        calls.append((id(parameters), bool(norm > max_norm)))
        original_clip(parameters, max_norm)

    original_clip = ddpg_module.clip_gradients
    monkeypatch.setattr(ddpg_module, "clip_gradients", recording_clip)
    critic_lists = {id(member.critic_parameters) for member in singles}
    mixed = 0  # updates in which clipping scaled the critic gradients of some members but not of others
    rng = np.random.default_rng(0)
    actor_steps = 0
    for _ in range(20):
        samples = [_sample(rng, obs_dim, reward_scale=scale) for scale in REWARD_SCALES]
        results = [member.update(sample) for member, sample in zip(singles, samples)]
        packed = pack.update(stack_samples(samples))
        torch.testing.assert_close(
            packed.critic_losses, torch.stack([r.critic_loss for r in results]), rtol=1e-5, atol=0
        )
        np.testing.assert_allclose(packed.td_errors, np.stack([r.td_errors for r in results]), rtol=1e-5, atol=1e-5)
        if results[0].actor_loss is None:
            assert packed.actor_losses is None
        else:
            actor_steps += 1
            expected = torch.stack([r.actor_loss for r in results])
            torch.testing.assert_close(packed.actor_losses, expected, rtol=1e-5, atol=1e-7)
        critic_clipped = [scaled for which, scaled in calls if which in critic_lists]
        mixed += 0 < sum(critic_clipped) < len(singles)
        calls.clear()
    assert actor_steps == 20 // cfg.policy_delay
    for k, single in enumerate(singles):
        _assert_member_matches(pack, k, single)
    assert mixed > 0


def test_a_member_does_not_depend_on_the_other_members_of_its_pack():
    """With target noise on: packs [a, b], [a, c], [c, a] and [a] give member a the same updates (own generator)."""
    cfg = dataclasses.replace(CFG, target_noise=0.2)
    a, b, c = _members(8, cfg, seeds=(0, 1, 2))
    packs = {
        "ab": PackedDDPG.from_members([copy.deepcopy(a), copy.deepcopy(b)], generators=[11, 12]),
        "ac": PackedDDPG.from_members([copy.deepcopy(a), copy.deepcopy(c)], generators=[11, 13]),
        "ca": PackedDDPG.from_members([copy.deepcopy(c), copy.deepcopy(a)], generators=[13, 11]),
        "a": PackedDDPG.from_members([copy.deepcopy(a)], generators=[11]),
    }
    where_a = {"ab": 0, "ac": 0, "ca": 1, "a": 0}
    rng = np.random.default_rng(1)
    for _ in range(10):
        sample_a, sample_b, sample_c = (_sample(rng, 8) for _ in range(3))
        others = {"ab": [sample_a, sample_b], "ac": [sample_a, sample_c], "ca": [sample_c, sample_a], "a": [sample_a]}
        results = {name: pack.update(stack_samples(others[name])) for name, pack in packs.items()}
        reference = results["ab"].td_errors[0]
        for name in ("ac", "ca", "a"):
            np.testing.assert_allclose(results[name].td_errors[where_a[name]], reference, rtol=1e-5, atol=1e-6)
    states = {name: pack.member_state_dict(where_a[name]) for name, pack in packs.items()}
    _assert_close(states["ac"], states["ab"], where="pack ac")
    _assert_close(states["ca"], states["ab"], where="pack ca")
    _assert_close(states["a"], states["ab"], where="pack a")
    # Left out, generators are seeded from each member's weights: again a's own, whatever its pack.
    defaults = [PackedDDPG.from_members([copy.deepcopy(x) for x in pair]) for pair in ((a, b), (c, a))]
    rng = np.random.default_rng(1)
    for _ in range(3):
        sample_a, sample_b, sample_c = (_sample(rng, 8) for _ in range(3))
        first = defaults[0].update(stack_samples([sample_a, sample_b])).td_errors[0]
        np.testing.assert_allclose(
            defaults[1].update(stack_samples([sample_c, sample_a])).td_errors[1], first, 1e-5, 1e-6
        )
    # ... and the noise acts: member a with another generator ends elsewhere.
    elsewhere = PackedDDPG.from_members([copy.deepcopy(a), copy.deepcopy(b)], generators=[99, 12])
    rng = np.random.default_rng(1)
    for _ in range(10):
        sample_a, sample_b, _ = (_sample(rng, 8) for _ in range(3))
        elsewhere.update(stack_samples([sample_a, sample_b]))
    moved = elsewhere.member_state_dict(0)["critics"]["weights.0"]
    assert not torch.allclose(moved, states["ab"]["critics"]["weights.0"], rtol=1e-4, atol=1e-6)


def test_a_member_drawing_from_its_single_runs_generator_state_makes_its_single_runs_updates():
    """member_generator() right after building the agent: the member's target noise is its single run's."""
    cfg = dataclasses.replace(CFG, target_noise=0.2)
    members, generators = [], []
    for seed in (3, 4):
        torch.manual_seed(seed)
        members.append(DDPG(8, ACTIONS, cfg))
        generators.append(member_generator())
    pack = PackedDDPG.from_members([copy.deepcopy(m) for m in members], generators=generators)
    rng = np.random.default_rng(2)
    samples = [[_sample(rng, 8) for _ in members] for _ in range(8)]
    for k, (seed, member) in enumerate(zip((3, 4), members)):
        torch.manual_seed(seed)  # the single run: its global generator as it was after building the agent
        DDPG(8, ACTIONS, cfg)
        for batch in samples:
            member.update(batch[k])
    for batch in samples:
        pack.update(stack_samples(batch))
    for k, member in enumerate(members):
        _assert_member_matches(pack, k, member)
    # The generator state goes where a single run's checkpoint keeps torch's (rng["torch"]) and back.
    state = pack.member_rng_state(1)
    assert state.dtype == torch.uint8 and state.shape == torch.get_rng_state().shape
    draws = torch.randn(5, generator=pack.generators[1])
    pack.set_member_rng_state(1, state)
    torch.testing.assert_close(torch.randn(5, generator=pack.generators[1]), draws, rtol=0, atol=0)


def _trained(obs_dim=8, updates=5, cfg=CFG, seeds=(0, 1, 2), history=None):
    members = _members(obs_dim, cfg, seeds, history)
    _standardise_some(members, obs_dim)
    pack = PackedDDPG.from_members(members)
    rng = np.random.default_rng(3)
    for _ in range(updates):
        pack.update(stack_samples([_sample(rng, obs_dim) for _ in members]))
    return members, pack


@pytest.mark.parametrize("variant", VARIANTS)
def test_member_state_dicts_are_ddpg_state_dicts_both_ways(tmp_path, variant):
    obs_dim, cfg, history = VARIANTS[variant]
    members, pack = _trained(obs_dim, cfg=cfg, history=history)
    for k in range(pack.count):
        state = pack.member_state_dict(k)
        # The format: keys, shapes and dtypes of a single DDPG's state (one made the usual way).
        template = members[k].state_dict()
        assert list(state) == list(template)
        for part in ("actor", "critics", "actor_target", "critic_targets"):
            assert [(key, t.shape, t.dtype) for key, t in state[part].items()] == [
                (key, t.shape, t.dtype) for key, t in template[part].items()
            ]
        for part in ("actor_optimizer", "critic_optimizer"):
            for key in ("exp_avg", "exp_avg_sq"):
                assert [t.shape for t in state[part][key]] == [t.shape for t in template[part][key]]
        # the networks at what they read (pool: the prepared width), the statistics at obs_dim
        width = obs_dim if history is None else members[k].encoding.width
        assert state["actor"]["net.0.weight"].shape == (cfg.actor_hidden[0], width)
        assert state["critics"]["weights.0"].shape == (2, width + ACTIONS, cfg.critic_hidden[0])
        assert state["input"]["mean"].shape == (obs_dim,)
        # pack -> member state -> (a checkpoint file) -> DDPG: the same tensors.
        save_checkpoint(tmp_path, {"agent": state})
        single = DDPG(obs_dim, ACTIONS, cfg, history)
        single.load_state_dict(load_checkpoint(tmp_path)["agent"])
        _assert_equal(single.state_dict(), state, where=f"member {k} through a DDPG")
        # DDPG state -> member -> member state: the same tensors (into another slot, too).
        _, other = _trained(obs_dim, cfg=cfg, seeds=(5, 6, 7), history=history)  # as many updates, other weights
        untouched = [other.member_state_dict(j) for j in range(other.count)]
        other.load_member_state_dict(2 - k, single.state_dict())
        for j in range(other.count):
            _assert_equal(other.member_state_dict(j), state if j == 2 - k else untouched[j], where=f"slot {j}")


def test_a_pack_updates_only_with_every_member_at_one_update_count():
    _, pack = _trained(updates=3)
    fresh = [DDPG(8, ACTIONS, CFG) for _ in range(pack.count)]
    pack.load_member_state_dict(0, fresh[0].state_dict())  # a state of 0 updates into a pack of 3
    assert pack.member_state_dict(0)["updates"] == 0 and pack.member_state_dict(1)["updates"] == 3
    with pytest.raises(RuntimeError, match="different update counts"):
        pack.update(stack_samples([_sample(np.random.default_rng(0), 8) for _ in range(pack.count)]))
    for k in (1, 2):
        pack.load_member_state_dict(k, fresh[k].state_dict())
    assert pack.updates == 0 and float(pack.critic_optimizer.steps) == 0  # every member at 0: so is the pack
    pack.update(stack_samples([_sample(np.random.default_rng(0), 8) for _ in range(pack.count)]))
    with pytest.raises(ValueError, match="different numbers of updates"):
        PackedDDPG.from_members([pack.member_agent(0), DDPG(8, ACTIONS, CFG)])
    old = fresh[0].state_dict()
    old["critics"] = {"0.net.0.weight": torch.zeros(1)}
    with pytest.raises(CheckpointError, match="separate networks"):
        pack.load_member_state_dict(0, old)


def test_a_pack_resumed_from_its_members_checkpoints_goes_on_as_the_uninterrupted_one():
    """What a pack trainer does after a kill: new members (a pack of fresh agents), each member's checkpoint
    loaded, generator states restored; the next updates are those the pack would have made."""
    cfg = dataclasses.replace(CFG, target_noise=0.2)
    rng = np.random.default_rng(6)
    batches = [stack_samples([_sample(rng, 8) for _ in range(3)]) for _ in range(8)]
    pack = PackedDDPG.from_members(_members(8, cfg))
    for batch in batches[:5]:
        pack.update(batch)
    saved = [(pack.member_state_dict(k), pack.member_rng_state(k)) for k in range(3)]
    resumed = PackedDDPG.from_members(_members(8, cfg))
    for k, (state, rng_state) in enumerate(saved):
        resumed.load_member_state_dict(k, state)
        resumed.set_member_rng_state(k, rng_state)
    for batch in batches[5:]:
        expected, result = pack.update(batch), resumed.update(batch)
        np.testing.assert_array_equal(result.td_errors, expected.td_errors)
    for k in range(3):
        _assert_equal(resumed.member_state_dict(k), pack.member_state_dict(k), where=f"member {k}")


@pytest.mark.parametrize("variant", VARIANTS)
def test_policies_act_as_the_members_and_load_into_a_plain_ddpg(variant):
    obs_dim, cfg, history = VARIANTS[variant]
    members, pack = _trained(obs_dim, cfg=cfg, history=history)
    obs = np.random.default_rng(4).normal(size=(pack.count, 7, obs_dim)).astype(np.float32)
    actions = pack.act(obs)
    assert actions.shape == (pack.count, 7, ACTIONS)
    np.testing.assert_allclose(pack.act(obs[:, 0]), actions[:, 0], rtol=1e-6, atol=1e-7)
    for k in range(pack.count):  # one member alone, as its DDPG.act: a batch or one observation
        np.testing.assert_allclose(pack.act_member(k, obs[k]), actions[k], rtol=1e-6, atol=1e-7)
        assert pack.act_member(k, obs[k, 3]).shape == (ACTIONS,)
        np.testing.assert_allclose(pack.act_member(k, obs[k, 3]), actions[k, 3], rtol=1e-6, atol=1e-7)
    for k in range(pack.count):
        policy = pack.member_policy_state(k)
        single = DDPG(obs_dim, ACTIONS, cfg, history)
        template = single.policy_state()
        assert [(key, t.shape) for key, t in policy["actor"].items()] == [
            (key, t.shape) for key, t in template["actor"].items()
        ]
        assert list(policy["input"]) == list(template["input"])
        assert not any(t.requires_grad for t in policy["actor"].values())
        copy.deepcopy(policy)  # kept as a candidate (agents.selection): plain tensors, no graph
        single.load_policy(policy)
        np.testing.assert_allclose(single.act(obs[k]), actions[k], rtol=1e-5, atol=1e-6)  # its own statistics
        _assert_equal(single.policy_state(), policy)
    # and back: a plain DDPG's policy (member 0's) into another member's slot acts as that DDPG.
    single = DDPG(obs_dim, ACTIONS, cfg, history)
    single.load_policy(pack.member_policy_state(0))
    pack.load_member_policy(2, single.policy_state())
    _assert_equal(pack.member_policy_state(2), single.policy_state())
    np.testing.assert_allclose(pack.act(obs)[2], single.act(obs[2]), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(pack.act(obs)[:2], actions[:2], rtol=1e-6, atol=1e-7)  # the others unchanged
    # A policy of pomsrl 0.2.0 (no input statistics) acts on raw observations.
    pack.load_member_policy(0, {"actor": pack.member_policy_state(0)["actor"]})
    torch.testing.assert_close(pack.mean[0], torch.zeros_like(pack.mean[0]))


@pytest.mark.parametrize("variant", VARIANTS)
def test_member_agent_is_a_ddpg_with_the_members_state_and_leaves_torchs_generator_alone(variant):
    obs_dim, cfg, history = VARIANTS[variant]
    members, pack = _trained(obs_dim, cfg=cfg, history=history)
    before = torch.get_rng_state()
    agent = pack.member_agent(1)
    assert torch.equal(torch.get_rng_state(), before)
    assert agent.encoding == members[1].encoding  # h from the members, where the config leaves it to the spec
    _assert_equal(agent.state_dict(), pack.member_state_dict(1))


def test_packs_refuse_what_they_cannot_hold():
    with pytest.raises(ValueError, match="generators"):
        PackedDDPG(8, ACTIONS, dataclasses.replace(CFG, target_noise=0.2), 2)
    conv = dataclasses.replace(CFG, history_encoder="conv", history=0)
    with pytest.raises(ValueError, match="member 1: agent.history_encoder = 'conv'.*dense and pool members"):
        PackedDDPG.from_members([DDPG(8, ACTIONS, CFG), DDPG(328, ACTIONS, conv, 41)])
    with pytest.raises(ValueError, match="dense and pool members"):
        PackedDDPG(328, ACTIONS, conv, 2, history=41)
    pool = VARIANTS["pool"][1]  # h from the spec: one config, one obs_dim, and still two histories
    with pytest.raises(ValueError, match="share the history encoder and h"):
        PackedDDPG.from_members([DDPG(328, ACTIONS, pool, 41), DDPG(328, ACTIONS, pool, 8)])
    with pytest.raises(ValueError, match="another config"):
        PackedDDPG.from_members([DDPG(8, ACTIONS, CFG), DDPG(8, ACTIONS, dataclasses.replace(CFG, tau=0.1))])
    with pytest.raises(ValueError, match="another config or shape"):
        PackedDDPG.from_members([DDPG(8, ACTIONS, CFG), DDPG(9, ACTIONS, CFG)])
    with pytest.raises(ValueError, match="at least one"):
        PackedDDPG.from_members([])
    pack = PackedDDPG.from_members(_members(8, CFG, seeds=(0,)))
    with pytest.raises(IndexError):
        pack.member_state_dict(1)
    with pytest.raises(ValueError, match="act takes"):
        pack.act(np.zeros((2, 3, 8), np.float32))


def test_stack_samples_stacks_every_field():
    rng = np.random.default_rng(5)
    samples = [_sample(rng, 8, n=16) for _ in range(3)]
    stacked = stack_samples(samples)
    assert stacked.observations.shape == (3, 16, 8) and stacked.discounts.shape == (3, 16)
    np.testing.assert_array_equal(stacked.weights[2], samples[2].weights)
    assert stack_samples([_sample(rng, 8, n=16, n_step=False) for _ in range(2)]).discounts is None
    with pytest.raises(ValueError, match="discounts"):
        stack_samples([samples[0], _sample(rng, 8, n=16, n_step=False)])


def test_retain_freed_memory_takes_effect_once_under_glibc():
    first = retain_freed_memory()
    assert retain_freed_memory() == first
    if platform.system() == "Linux" and platform.libc_ver()[0] == "glibc":
        assert first
