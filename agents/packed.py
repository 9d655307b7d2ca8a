"""K independent DDPG runs (K seeds, one algorithm and config) trained together in one batched step.

An update of the shipped agent (64x64 networks, twin critics, batch 256) is a hundred-odd small
kernels: on one thread here about 40% of its time goes to matrix products and the rest to the
cost of launching kernels and of autograd. :class:`PackedDDPG` keeps the K members' actors,
critics and targets as stacked tensors and runs every kernel once for all of them, so that cost
is paid once per pack; the products' arithmetic stays per member, which bounds the gain (about
2x per member at h = 1 and K = 10, 1.3x at h = 41, where the 328-entry input layer's products
dominate: ``benchmarks/packed_update.py``).

Per member, an update is the computation :meth:`DDPG.update <pomsrl.agents.ddpg.DDPG.update>`
makes (the tests compare the two to float tolerance, ``tests/agents/test_packed.py``):

* the loss is the sum of the members' losses, so each member's gradient is its own;
* gradient clipping scales each member's gradients by its own global norm (over its slices of
  the stacked tensors, not over the pack);
* Adam is elementwise, so one fused step over the stacked tensors is K optimisers with the same
  step count: the members step together (they must be at one update count to update);
* target policy smoothing draws each member's noise from a ``torch.Generator`` of its own, so a
  member's random stream does not depend on which other members share its pack, nor on its
  place in it. :func:`member_generator` taken right after building a member's DDPG makes those
  draws the ones its single run would make (the K draws per update are the update's one loop
  over members). A member's generator state is :meth:`PackedDDPG.member_rng_state`, in the
  format of ``torch.get_rng_state()``: what a single run's checkpoint keeps as ``rng["torch"]``.

Layout: features by batch. Activations are (K or K*C, features, B), member-major; the hidden
and output layers' weights are in ``nn.Linear``'s (fan_out, fan_in) layout, (K, ...) for actors
and (K*C, ...) for critics, biases (..., fan_out, 1), so that every layer is one
``torch.baddbmm`` and no activation is copied: the critics' input layer is one product for all
C critics of a member, and its output (K, C*H1, B) *is* the (K*C, H1, B) input of their next
layer (batch by features, it would have to be copied there). Input layers keep their weights
as (K, fan_in, fan_out), the layout in which their gradients are the fast products
(:class:`_InputLayer`); the critics' as a state part (K, width, C*H1) (width: obs_dim, or a
"pool" history's prepared width, below) and an action part (K, action_dim, C*H1), so that no
state-action concatenation is built and the actor's gradient skips the state part (as
:meth:`Critics.first <pomsrl.agents.networks.Critics.first>` does).
The member views (:meth:`PackedDDPG.member_state_dict`, :meth:`PackedDDPG.member_policy_state`)
turn this back into the exact formats :class:`DDPG` saves, so a member's checkpoint and
``best.pt`` load into a plain DDPG, and a plain DDPG's into a member.

History encoders (``agent.history_encoder``): a pack holds "dense" members and "pool" ones.
"pool" has no parameters (:class:`~pomsrl.agents.networks.HistoryPooling`, block means of the
older states, the newest in full): its networks are the MLPs above on the prepared width, and
each batch of observations is standardised (obs_dim entries, each member with its statistics)
and then prepared once, as :meth:`DDPG.inputs <pomsrl.agents.ddpg.DDPG.inputs>` does. "conv"
has a window encoder of its own in every network, which a pack does not stack: it is refused.
"""

from __future__ import annotations

import ctypes
import hashlib
from collections import OrderedDict
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
import torch

from pomsrl.agents.ddpg import DDPG, actor_penalty_weights, make_history_encoding, target_value
from pomsrl.agents.errors import CheckpointError
from pomsrl.agents.losses import CRITIC_LOSSES
from pomsrl.agents.networks import HistoryPooling
from pomsrl.agents.optim import Adam
from pomsrl.agents.replay import ReplaySample

if TYPE_CHECKING:  # agents.config reads the learners' table, which builds this module's learner (lazily,
    # but tests/test_layers.py counts every import): at run time this would close a cycle
    from pomsrl.agents.config import AgentConfig

__all__ = ["PackedDDPG", "PackedUpdateResult", "member_generator", "retain_freed_memory", "stack_samples"]

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
_retaining = False


class PackedUpdateResult(NamedTuple):
    """What one packed update reports, per member (losses as tensors, so reading them is the caller's choice)."""

    critic_losses: torch.Tensor  # (K,)
    actor_losses: torch.Tensor | None  # (K,); None on updates without an actor step (policy_delay > 1)
    td_errors: np.ndarray  # (K, B) Q(s, a) - y of each member's first critic, for its buffer's priorities


def member_generator() -> torch.Generator:
    """A generator holding a copy of torch's global random state now.

    Call it right after building a member's :class:`DDPG` under the member's seed (what the
    trainer does: ``set_random_seed(seed)``, then ``DDPG(...)``): a single run of that seed draws
    its target policy smoothing noise from exactly this state, so the member then draws the same
    noise its single run would (the only draws from torch's global generator during training).
    """
    generator = torch.Generator()
    generator.set_state(torch.get_rng_state())
    return generator


def stack_samples(samples: Sequence[ReplaySample]) -> ReplaySample:
    """K minibatches (one per member, equal sizes) as one: every field stacked as (K, B, ...)."""
    discounts = [s.discounts for s in samples]
    if any(d is None for d in discounts) and not all(d is None for d in discounts):
        raise ValueError("stack_samples: either every sample has n-step discounts or none has")
    fields = {
        name: np.stack([getattr(s, name) for s in samples]) for name in ReplaySample._fields if name != "discounts"
    }
    stacked = None if discounts[0] is None else np.stack(discounts)  # type: ignore[arg-type]
    return ReplaySample(**fields, discounts=stacked)


def retain_freed_memory() -> bool:
    """Keep freed heap memory in the process instead of handing it back to the OS (glibc only).

    A packed update allocates and frees tens of megabyte-sized tensors. glibc's default returns
    freed memory at the top of the heap to the OS once more than twice the largest recent block
    is free, and serves blocks above a moving threshold by mmap, so every update page-faults
    those megabytes back in (measured at K = 10, h = 1: 420 faults and 0.7 ms of a 5 ms update).
    Fixed thresholds (trim above 256 MiB, mmap from 32 MiB) stop that; the cost is that the
    process keeps its peak heap. Process-wide, so called once; returns whether it took effect
    (False where the C library has no glibc ``mallopt``).
    """
    global _retaining
    if not _retaining:
        try:
            mallopt = ctypes.CDLL(None).mallopt
        except (OSError, AttributeError):
            return False
        _retaining = mallopt(_M_TRIM_THRESHOLD, 256 << 20) == 1 and mallopt(_M_MMAP_THRESHOLD, 32 << 20) == 1
    return _retaining


def _content_seed(member: DDPG) -> int:
    """A seed from a hash of the member's actor weights: its own, whatever pack it is in."""
    digest = hashlib.sha256()
    for parameter in member.actor_parameters:
        digest.update(parameter.detach().numpy().tobytes())
    return int.from_bytes(digest.digest()[:8], "little")


def _tensor(values: Any) -> torch.Tensor:
    return values if isinstance(values, torch.Tensor) else torch.from_numpy(np.asarray(values, dtype=np.float32))


class _InputLayer(torch.autograd.Function):
    """An input layer, features by batch: bias (K, F, 1) + sum_i W_i^T x_i for weights W_i (K, in_i, F)
    and inputs x_i (K, in_i, B), (K, F, B); the inputs are data (no gradient flows to them).

    What ``torch.baddbmm`` computes with the weights transposed; the backward is written out so
    that a weight's gradient is the product x_i g^T, (in_i, B) @ (B, F), in its own layout, where
    autograd would form (g x_i^T)^T, (F, B) @ (B, in_i): on inputs of 2 to 10 entries that narrow
    product is 3 to 4 times slower (MKL, one thread; at K = 10 and h = 1 about 0.3 ms of a 4 ms update).
    """

    @staticmethod
    def forward(ctx: Any, bias: torch.Tensor, *pairs: torch.Tensor) -> torch.Tensor:  # pairs: W_0, x_0, W_1, ...
        weights, inputs = pairs[0::2], pairs[1::2]
        out = torch.baddbmm(bias, weights[0].transpose(1, 2), inputs[0])
        for weight, x in zip(weights[1:], inputs[1:]):
            out.baddbmm_(weight.transpose(1, 2), x)
        ctx.save_for_backward(*inputs)
        return out

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        grad_t = grad.transpose(1, 2)
        grads: list[torch.Tensor | None] = [grad.sum(dim=2, keepdim=True)]
        for x in ctx.saved_tensors:
            grads += [torch.bmm(x, grad_t), None]
        return tuple(grads)


_REFUSED = (
    "{what}: agent.history_encoder = {encoder} gives every network a window encoder with parameters of its own, "
    'which a pack does not stack; a pack holds dense and pool members only (agent.history_encoder = "dense" or "pool")'
)


def _gradients(parameters: Sequence[torch.Tensor]) -> list[torch.Tensor]:
    return [p.grad for p in parameters]  # type: ignore[misc]  # every parameter has one after backward


class PackedDDPG:
    """K DDPG members with stacked actors, critics, targets and optimisers, updated in one step.

    Build one with :meth:`from_members` (the constructor's networks are zeros until members are
    loaded). The members share the config and the shapes, and with ``agent.history_encoder =
    "pool"`` the encoding (h): the input statistics are then obs_dim wide, the networks read the
    prepared width.

    :param obs_dim: length of the (stacked) observation vector.
    :param action_dim: length of the action vector.
    :param cfg: the members' agent config.
    :param count: K, the number of members.
    :param generators: one target-noise generator per member (a ``torch.Generator``, or an int
        seeding a new one); may be left out only when ``cfg.target_noise`` is 0
        (:meth:`from_members` has a default).
    :param retain_memory: call :func:`retain_freed_memory` (process-wide; about 13% of a K = 10
        update on the shipped agent).
    :param history: h, states per observation, as :class:`DDPG` takes it (read with a history
        encoder only; default ``cfg.history``).
    """

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        cfg: AgentConfig,
        count: int,
        generators: Sequence[torch.Generator | int] | None = None,
        retain_memory: bool = True,
        history: int | None = None,
    ) -> None:
        if count < 1:
            raise ValueError(f"a pack needs at least one member, got {count}")
        self.cfg = cfg
        self.count = count
        self.obs_dim, self.action_dim = obs_dim, action_dim
        encoding = make_history_encoding(cfg, obs_dim, history)
        if encoding is not None and not isinstance(encoding, HistoryPooling):
            raise ValueError(_REFUSED.format(what="PackedDDPG", encoder=repr(cfg.history_encoder)))
        self.encoding = encoding
        self.history = None if encoding is None else encoding.history
        self.width = width = obs_dim if encoding is None else encoding.width  # what the networks read
        self.n_critics = 2 if cfg.twin_critics else 1
        if generators is None:
            if cfg.target_noise > 0:
                raise ValueError(
                    "target policy smoothing (agent.target_noise > 0) draws each member's noise from its own "
                    "generator: pass generators (member_generator() right after building each member, or seeds)"
                )
            generators = [0] * count
        if len(generators) != count:
            raise ValueError(f"{len(generators)} generators for {count} members")
        self.generators = [
            g if isinstance(g, torch.Generator) else torch.Generator().manual_seed(g) for g in generators
        ]

        K, C = count, self.n_critics
        actor_sizes = [width, *cfg.actor_hidden, action_dim]
        critic_sizes = [width + action_dim, *cfg.critic_hidden, 1]
        self._actor_sizes, self._critic_sizes = actor_sizes, critic_sizes

        def zeros(*shape: int) -> torch.Tensor:
            return torch.zeros(shape).requires_grad_(True)

        # Actor: listed weight, bias, weight, ...: the input layer's weight (K, in, out), the others' (K, out, in),
        # biases (K, out, 1) (see _InputLayer for the input layer's layout).
        self.actor_parameters = [zeros(K, width, actor_sizes[1]), zeros(K, actor_sizes[1], 1)]
        self.actor_parameters += [
            t for i, o in zip(actor_sizes[1:-1], actor_sizes[2:]) for t in (zeros(K, o, i), zeros(K, o, 1))
        ]
        # Critics: the input layer's state part (K, width, C*H1), action part (K, action_dim, C*H1) and
        # bias (K, C*H1, 1), critic c's units at c*H1:(c+1)*H1; then (K*C, out, in) weights, (K*C, out, 1) biases.
        h1 = critic_sizes[1]
        self.critic_parameters = [zeros(K, width, C * h1), zeros(K, action_dim, C * h1), zeros(K, C * h1, 1)]
        self.critic_parameters += [
            t for i, o in zip(critic_sizes[1:-1], critic_sizes[2:]) for t in (zeros(K * C, o, i), zeros(K * C, o, 1))
        ]
        # The same tensors outside autograd, for the actor's step: it needs no critic gradient.
        self._critic_constants = [p.detach() for p in self.critic_parameters]
        self.actor_target = [p.detach().clone() for p in self.actor_parameters]
        self.critic_targets = [p.detach().clone() for p in self.critic_parameters]
        self.actor_optimizer = Adam(self.actor_parameters, lr=cfg.actor_lr)
        self.critic_optimizer = Adam(self.critic_parameters, lr=cfg.critic_lr)
        self._targets = [*self.actor_target, *self.critic_targets]
        self._sources = [*self.actor_parameters, *self.critic_parameters]
        self.mean = torch.zeros(K, 1, obs_dim)
        self.std = torch.ones(K, 1, obs_dim)
        self._standardises = False  # while every member's statistics are (0, 1): skip two passes
        self.loss = CRITIC_LOSSES[cfg.critic_loss]
        self.action_penalty = actor_penalty_weights(cfg, action_dim).view(1, action_dim, 1)
        self.updates = 0
        self._noise = torch.empty(0)
        self._noise_rows: list[torch.Tensor] = []
        self._pending: dict[int, tuple[int, float, float]] = {}  # members loaded at other counts than the pack's
        if retain_memory:
            retain_freed_memory()

    # -- construction ----------------------------------------------------------------------
    @classmethod
    def from_members(
        cls,
        members: Sequence[DDPG],
        generators: Sequence[torch.Generator | int] | None = None,
        retain_memory: bool = True,
    ) -> PackedDDPG:
        """A pack of copies of ``members``: weights, targets, optimiser states, input statistics, update count.

        The members must share config and shapes, their history encoding ("dense" or "pool", one h)
        included, and have made the same number of updates (they step together from here on).
        ``retain_memory``: see the class. ``generators``: see the class; left out, member k's
        generator is seeded from a hash of its actor's weights, which makes its noise its own (the
        same in any pack) but not the draws its single run would make: for those, pass
        :func:`member_generator` taken right after building each member. The DDPGs themselves are
        not changed and not used afterwards.
        """
        if not members:
            raise ValueError("a pack needs at least one member")
        for k, member in enumerate(members):
            if member.encoding is not None and not isinstance(member.encoding, HistoryPooling):
                raise ValueError(_REFUSED.format(what=f"member {k}", encoder=repr(member.cfg.history_encoder)))
        first = members[0]
        obs_dim, action_dim = first.standardiser.mean.shape[0], first.actor_parameters[-1].shape[0]
        for k, member in enumerate(members):
            shape = (member.standardiser.mean.shape[0], member.actor_parameters[-1].shape[0])
            if member.cfg != first.cfg or shape != (obs_dim, action_dim):
                raise ValueError(f"member {k} has another config or shape than member 0: a pack shares both")
            if member.encoding != first.encoding:
                raise ValueError(
                    f"member {k} reads its history as {member.encoding}, member 0 as {first.encoding}: "
                    "a pack's members share the history encoder and h"
                )
        if generators is None:
            generators = [_content_seed(member) for member in members]
        history = None if first.encoding is None else first.encoding.history
        pack = cls(obs_dim, action_dim, first.cfg, len(members), generators, retain_memory, history)
        for k, member in enumerate(members):
            pack.load_member_state_dict(k, member.state_dict())
        if pack._pending:
            counts = [member.updates for member in members]
            raise ValueError(
                f"the members have made different numbers of updates ({counts}): a pack's members step together"
            )
        return pack

    # -- acting --------------------------------------------------------------------------------
    @torch.no_grad()
    def act(self, observations: np.ndarray) -> np.ndarray:
        """Every member's mu(s^h) in [-1, 1], no exploration noise: (K, n, obs_dim) -> (K, n, action_dim),
        or (K, obs_dim) -> (K, action_dim), each member on its own observations with its own statistics."""
        obs = _tensor(observations)
        single = obs.ndim == 2
        if single:
            obs = obs.unsqueeze(1)
        if obs.ndim != 3 or obs.shape[0] != self.count:
            raise ValueError(f"act takes (K={self.count}, n, {self.obs_dim}) observations, got {tuple(obs.shape)}")
        actions = torch.tanh(self._actor(self.actor_parameters, self._inputs(obs), False))
        actions = actions.transpose(1, 2)
        return (actions[:, 0] if single else actions).contiguous().numpy()

    @torch.no_grad()
    def act_member(self, k: int, obs: np.ndarray) -> np.ndarray:
        """Member k's :meth:`DDPG.act`: mu(s^h) for one observation (1-d) or a batch (2-d), no noise."""
        self._check_member(k)
        batch = _tensor(obs)
        single = batch.ndim == 1
        batch = batch.reshape(1, -1, self.obs_dim)
        if self._standardises:
            batch = (batch - self.mean[k]) / self.std[k]
        layers = [t[k : k + 1] for t in self.actor_parameters]
        actions = torch.tanh(self._actor(layers, self._prepare(batch), False))[0].T  # (n, action_dim)
        return (actions[0] if single else actions).contiguous().numpy()

    def _standardise(self, obs: torch.Tensor) -> torch.Tensor:
        # A member with statistics (0, 1) gets (s - 0) / 1 = s exactly, as its DDPG would skip it.
        return (obs - self.mean) / self.std if self._standardises else obs

    def _inputs(self, obs: torch.Tensor) -> torch.Tensor:
        """What every member's networks read of its observations (K, B, obs_dim): standardised with its
        statistics, then prepared (:meth:`DDPG.inputs`), features by batch: (K, width, B)."""
        return self._prepare(self._standardise(obs))

    def _prepare(self, obs: torch.Tensor) -> torch.Tensor:
        """Standardised observations (K', B, obs_dim) as the networks read them, (K', width, B): the
        history encoding's prepared rows (one call for all K' * B of them), transposed."""
        if self.encoding is None:
            return obs.transpose(1, 2)
        count, batch = obs.shape[:2]
        prepared = self.encoding.prepare(obs.reshape(count * batch, self.obs_dim))
        return prepared.view(count, batch, self.width).transpose(1, 2)

    # -- the networks, features by batch ---------------------------------------------------------
    @staticmethod
    def _actor(layers: Sequence[torch.Tensor], x: torch.Tensor, grad: bool) -> torch.Tensor:
        """Pre-tanh actor output (K, action_dim, B) of inputs x (K, width, B); ``grad``: for a gradient step."""
        if grad:
            x = _InputLayer.apply(layers[1], layers[0], x).relu_()
        else:
            x = torch.baddbmm(layers[1], layers[0].transpose(1, 2), x).relu_()
        last = len(layers) - 2
        for i in range(2, last, 2):
            x = torch.baddbmm(layers[i + 1], layers[i], x).relu_()
        return torch.baddbmm(layers[last + 1], layers[last], x)

    def _critics(
        self, layers: Sequence[torch.Tensor], obs: torch.Tensor, action: torch.Tensor, grad: bool
    ) -> torch.Tensor:
        """Q of every member's every critic, (K, C, B), for obs (K, width, B) and action (K, action_dim, B)."""
        K, C, B = self.count, self.n_critics, obs.shape[2]
        # (K, C*H1, B) is (K*C, H1, B): every critic's input layer in one product. In-place ops
        # only on tensors that are no views (on a view, autograd would copy the whole base back).
        if grad:
            x = _InputLayer.apply(layers[2], layers[0], obs, layers[1], action)
        else:
            x = torch.baddbmm(layers[2], layers[0].transpose(1, 2), obs).baddbmm_(layers[1].transpose(1, 2), action)
        x = x.relu_().view(K * C, -1, B)
        for i in range(3, len(layers) - 2, 2):
            x = torch.baddbmm(layers[i + 1], layers[i], x).relu_()
        return torch.baddbmm(layers[-1], layers[-2], x).view(K, C, B)

    def _first_critic(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q_1 of every member (K, B): the critic the actor ascends, read from the critics' first slices.

        Its weights enter as constants: the actor's gradient flows through them to the action only.
        """
        K, C, B = self.count, self.n_critics, obs.shape[2]
        layers = self._critic_constants
        h1 = layers[2].shape[1] // C

        def first(t: torch.Tensor) -> torch.Tensor:
            return t.view(K, C, -1, t.shape[2])[:, 0]

        state, act = layers[0][:, :, :h1].transpose(1, 2), layers[1][:, :, :h1].transpose(1, 2)
        x = torch.baddbmm(layers[2][:, :h1], state, obs).baddbmm_(act, action).relu_()
        for i in range(3, len(layers) - 2, 2):
            x = torch.baddbmm(first(layers[i + 1]), first(layers[i]), x).relu_()
        return torch.baddbmm(first(layers[-1]), first(layers[-2]), x).view(K, B)

    def _target_noise(self, batch: int) -> torch.Tensor:
        """(K, B, action_dim) standard normal noise, member k's from its own generator (as randn_like would)."""
        if self._noise.shape[1:2] != (batch,):
            self._noise = torch.empty(self.count, batch, self.action_dim)
            self._noise_rows = list(self._noise.unbind(0))
        for row, generator in zip(self._noise_rows, self.generators):
            row.normal_(generator=generator)
        return self._noise

    def _clip(self, gradients: Sequence[torch.Tensor], max_norm: float) -> None:
        """Scale each member's gradients so that their global L2 norm (over its slices) is at most ``max_norm``."""
        K = self.count
        rows = [g.view(K, -1) for g in gradients]
        norms = torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(r, dim=1) for r in rows]), dim=0)
        scale = torch.clamp(max_norm / (norms + 1e-6), max=1.0).unsqueeze(1)  # (K, 1)
        torch._foreach_mul_(rows, [scale] * len(rows))

    # -- the update ---------------------------------------------------------------------------------
    def update(self, batch: ReplaySample) -> PackedUpdateResult:
        """One gradient step of every member's critic(s), every ``policy_delay`` one of its actor and targets.

        ``batch`` holds the members' minibatches stacked, every field (K, B, ...) (:func:`stack_samples`);
        ``indices`` and ``rho`` are not read.
        """
        if self._pending:
            self._refuse_mixed_counts()
        cfg = self.cfg
        obs = self._inputs(_tensor(batch.observations))  # (K, width, B)
        actions = _tensor(batch.actions).transpose(1, 2)
        rewards = _tensor(batch.rewards) * cfg.reward_scale  # (K, B)
        next_obs = self._inputs(_tensor(batch.next_observations))
        not_done = 1.0 - _tensor(batch.terminated)
        discount = cfg.gamma if batch.discounts is None else _tensor(batch.discounts)
        weights = _tensor(batch.weights).unsqueeze(1)  # (K, 1, B)

        with torch.no_grad():
            next_actions = torch.tanh(self._actor(self.actor_target, next_obs, False))  # (K, action_dim, B)
            if cfg.target_noise > 0:
                noise = self._target_noise(next_obs.shape[2]).transpose(1, 2)
                noise = (noise * cfg.target_noise).clamp(-cfg.target_noise_clip, cfg.target_noise_clip)
                next_actions = (next_actions + noise).clamp(-1.0, 1.0)
            target_q = target_value(
                self._critics(self.critic_targets, next_obs, next_actions, False), cfg.target_min_weight, dim=1
            )
            y = rewards + discount * not_done * target_q  # (K, B)
        td_errors = self._critics(self.critic_parameters, obs, actions, True) - y.unsqueeze(1)  # (K, C, B)
        critic_losses = (weights * self.loss(td_errors, cfg.huber_delta)).mean(dim=2).sum(dim=1)
        self.critic_optimizer.zero_grad()
        critic_losses.sum().backward()
        if cfg.grad_clip > 0:
            self._clip(_gradients(self.critic_parameters), cfg.grad_clip)
        self.critic_optimizer.step()
        self.updates += 1

        actor_losses: torch.Tensor | None = None
        if self.updates % cfg.policy_delay == 0:
            pre_tanh = self._actor(self.actor_parameters, obs, True)  # (K, action_dim, B)
            actor_losses = -self._first_critic(obs, torch.tanh(pre_tanh)).mean(dim=1)
            if cfg.actor_reg > 0:
                actor_losses = actor_losses + (pre_tanh.square() * self.action_penalty).mean(dim=(1, 2))
            self.actor_optimizer.zero_grad()
            actor_losses.sum().backward(inputs=self.actor_parameters)
            if cfg.grad_clip > 0:
                self._clip(_gradients(self.actor_parameters), cfg.grad_clip)
            self.actor_optimizer.step()
            torch._foreach_lerp_(self._targets, self._sources, cfg.tau)
        return PackedUpdateResult(
            critic_losses.detach(),
            None if actor_losses is None else actor_losses.detach(),
            td_errors[:, 0].detach().numpy(),
        )

    # -- per-member views in DDPG's formats -----------------------------------------------------------
    def _actor_keys(self) -> list[str]:
        """Actor.state_dict()'s keys: its nn.Sequential's Linear layers sit at 0, 2, 4, ... (ReLUs between)."""
        return [f"net.{2 * i}.{kind}" for i in range(len(self._actor_sizes) - 1) for kind in ("weight", "bias")]

    def _critic_keys(self) -> list[str]:
        """Critics.state_dict()'s keys, in Critics.parameters()' order: the weights, then the biases."""
        layers = range(len(self._critic_sizes) - 1)
        return [f"weights.{i}" for i in layers] + [f"biases.{i}" for i in layers]

    @staticmethod
    def _actor_slices(tensors: Sequence[torch.Tensor], k: int) -> list[torch.Tensor]:
        """Views of member k in actor-shaped pack tensors, shaped as Actor.parameters(): weights (out, in),
        biases (out,)."""
        views = [t.detach()[k] for t in tensors]  # detached: what is read or written here is no graph's
        return [v.T if i == 0 else v if i % 2 == 0 else v[:, 0] for i, v in enumerate(views)]

    def _actor_member(self, tensors: Sequence[torch.Tensor], k: int) -> list[torch.Tensor]:
        return [t.clone(memory_format=torch.contiguous_format) for t in self._actor_slices(tensors, k)]

    def _load_actor_member(self, tensors: Sequence[torch.Tensor], k: int, values: Sequence[torch.Tensor]) -> None:
        for mine, value in zip(self._actor_slices(tensors, k), values):
            mine.copy_(value)

    def _critic_slices(self, tensors: Sequence[torch.Tensor], k: int) -> list[list[torch.Tensor]]:
        """Views of member k in critic-shaped pack tensors, shaped as Critics.parameters(): per layer its
        weight (C, in, out) (the input layer's as its state and action parts), then per layer its bias (C, 1, out)."""
        C = self.n_critics
        tensors = [t.detach() for t in tensors]  # what is read or written here is no graph's
        state, action = (t[k].view(t.shape[1], C, -1).transpose(0, 1) for t in tensors[:2])  # (C, in_part, H1)
        weights = [[state, action]]
        biases = [[tensors[2][k].view(C, -1, 1).transpose(1, 2)]]
        for i in range(3, len(tensors), 2):
            weights.append([tensors[i][k * C : (k + 1) * C].transpose(1, 2)])
            biases.append([tensors[i + 1][k * C : (k + 1) * C].transpose(1, 2)])
        return weights + biases

    def _critic_member(self, tensors: Sequence[torch.Tensor], k: int) -> list[torch.Tensor]:
        return [torch.cat(parts, dim=1) for parts in self._critic_slices(tensors, k)]  # cat: a contiguous copy

    def _load_critic_member(self, tensors: Sequence[torch.Tensor], k: int, values: Sequence[torch.Tensor]) -> None:
        for parts, value in zip(self._critic_slices(tensors, k), values):
            for part, piece in zip(parts, value.split([p.shape[1] for p in parts], dim=1)):
                part.copy_(piece)

    def _check_member(self, k: int) -> None:
        if not 0 <= k < self.count:
            raise IndexError(f"member {k} of a pack of {self.count}")

    def member_policy_state(self, k: int) -> dict[str, Any]:
        """Member k's :meth:`DDPG.policy_state`: its actor (``nn.Linear`` layout) and input statistics (``best.pt``)."""
        self._check_member(k)
        actor = OrderedDict(zip(self._actor_keys(), self._actor_member(self.actor_parameters, k)))
        return {"actor": actor, "input": self._member_input(k)}

    def _member_input(self, k: int) -> dict[str, torch.Tensor]:
        return OrderedDict(mean=self.mean[k, 0].clone(), std=self.std[k, 0].clone())

    @torch.no_grad()
    def load_member_policy(self, k: int, policy: dict[str, Any]) -> None:
        """Load what :meth:`DDPG.policy_state` (or :meth:`member_policy_state`) saved into member k's actor,
        as :meth:`DDPG.load_policy` does (the actor target and critics are left as they are)."""
        self._check_member(k)
        actor = policy["actor"]
        self._load_actor_member(self.actor_parameters, k, [actor[key] for key in self._actor_keys()])
        self._load_member_input(k, policy.get("input"))

    def set_member_input_statistics(self, k: int, mean: torch.Tensor, std: torch.Tensor) -> None:
        """From now on, member k's actor and critics see (s - mean) / std (``agent.input_norm``)."""
        self._check_member(k)
        self.mean[k, 0].copy_(mean)
        self.std[k, 0].copy_(std)
        self._standardises = not (bool((self.mean == 0).all()) and bool((self.std == 1).all()))

    def _load_member_input(self, k: int, state: dict[str, torch.Tensor] | None) -> None:
        if state is None:  # a policy of pomsrl 0.2.0, before input_norm: none used
            state = {"mean": torch.zeros(self.obs_dim), "std": torch.ones(self.obs_dim)}
        self.set_member_input_statistics(k, state["mean"], state["std"])

    def member_state_dict(self, k: int) -> dict[str, Any]:
        """Member k's :meth:`DDPG.state_dict`: the same keys, shapes and values a single run's agent would save."""
        self._check_member(k)
        actor_keys, critic_keys = self._actor_keys(), self._critic_keys()

        updates, actor_steps, critic_steps = self._member_counts(k)

        def adam(optimizer: Adam, member: Any, steps: float) -> dict[str, Any]:
            return {
                "step": torch.tensor(steps, dtype=optimizer.steps.dtype),
                "exp_avg": member(optimizer.exp_avgs, k),
                "exp_avg_sq": member(optimizer.exp_avg_sqs, k),
            }

        with torch.no_grad():
            return {
                "actor": OrderedDict(zip(actor_keys, self._actor_member(self.actor_parameters, k))),
                "critics": OrderedDict(zip(critic_keys, self._critic_member(self.critic_parameters, k))),
                "actor_target": OrderedDict(zip(actor_keys, self._actor_member(self.actor_target, k))),
                "critic_targets": OrderedDict(zip(critic_keys, self._critic_member(self.critic_targets, k))),
                "actor_optimizer": adam(self.actor_optimizer, self._actor_member, actor_steps),
                "critic_optimizer": adam(self.critic_optimizer, self._critic_member, critic_steps),
                "input": self._member_input(k),
                "updates": updates,
            }

    def _counts(self) -> tuple[int, float, float]:
        """The pack's update count and its actor's and critics' Adam step counts (every member's)."""
        return self.updates, float(self.actor_optimizer.steps), float(self.critic_optimizer.steps)

    def _member_counts(self, k: int) -> tuple[int, float, float]:
        return self._pending.get(k, self._counts())

    @torch.no_grad()
    def load_member_state_dict(self, k: int, state: dict[str, Any]) -> None:
        """Load a :meth:`DDPG.state_dict` (a single run's, or :meth:`member_state_dict`) into member k.

        The members step together, so a state of another update count than the pack's leaves the
        pack unable to update until every member has been loaded at that count, which the pack
        then takes on (resuming a pack: load each member's checkpoint).
        """
        self._check_member(k)
        if "weights.0" not in state["critics"]:
            raise CheckpointError(
                "this checkpoint keeps its critics as separate networks (written by pomsrl 0.2.0 or older); "
                "a pack stacks them and cannot load it"
            )
        actor_keys, critic_keys = self._actor_keys(), self._critic_keys()
        for tensors, name in ((self.actor_parameters, "actor"), (self.actor_target, "actor_target")):
            self._load_actor_member(tensors, k, [state[name][key] for key in actor_keys])
        for tensors, name in ((self.critic_parameters, "critics"), (self.critic_targets, "critic_targets")):
            self._load_critic_member(tensors, k, [state[name][key] for key in critic_keys])
        for optimizer, name, load in (
            (self.actor_optimizer, "actor_optimizer", self._load_actor_member),
            (self.critic_optimizer, "critic_optimizer", self._load_critic_member),
        ):
            load(optimizer.exp_avgs, k, state[name]["exp_avg"])
            load(optimizer.exp_avg_sqs, k, state[name]["exp_avg_sq"])
        self._load_member_input(k, state.get("input"))
        counts = (
            int(state["updates"]),
            float(state["actor_optimizer"]["step"]),
            float(state["critic_optimizer"]["step"]),
        )
        self._pending.pop(k, None)
        if counts != self._counts():
            self._pending[k] = counts
        if len(self._pending) == self.count and len(set(self._pending.values())) == 1:
            self.updates = counts[0]  # every member is at these counts now: so is the pack
            self.actor_optimizer.steps.fill_(counts[1])
            self.critic_optimizer.steps.fill_(counts[2])
            self._pending.clear()

    def _refuse_mixed_counts(self) -> None:
        if self._pending:
            counts = {k: self._member_counts(k)[0] for k in range(self.count)}
            raise RuntimeError(
                f"the members of this pack are at different update counts ({counts}): they step together, so "
                "load every member's state at one count first (a pack resumes from checkpoints of one step)"
            )

    def member_rng_state(self, k: int) -> torch.Tensor:
        """Member k's target-noise generator state, in ``torch.get_rng_state()``'s format: what a single
        run's checkpoint keeps as its torch state (``rng["torch"]``), the one torch generator it draws from."""
        self._check_member(k)
        return self.generators[k].get_state()

    def set_member_rng_state(self, k: int, state: torch.Tensor) -> None:
        self._check_member(k)
        self.generators[k].set_state(state)

    def member_agent(self, k: int) -> DDPG:
        """A new single :class:`DDPG` holding member k's full state (to evaluate it alone, say).

        Its construction draws from torch's global generator, which is saved and restored around it.
        """
        with torch.random.fork_rng(devices=[]):
            agent = DDPG(self.obs_dim, self.action_dim, self.cfg, self.history)
        agent.load_state_dict(self.member_state_dict(k))
        return agent
