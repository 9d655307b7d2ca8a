"""DDPG (Lillicrap et al. 2016) with TD3's stabilisers as options, one update read top to bottom.

The agent works in the normalised action space [-1, 1]; the training loop scales actions to
the environment's bounds. Importance-sampling weights from prioritised buffers scale the
critic's per-sample losses (uniform replay passes weights of 1); the TD errors go back to the
buffer as new priorities. With every option off this is the paper's DDPG (eqs. 12-15); the
options are TD3's (Fujimoto et al. 2018: twin critics, target policy smoothing, delayed actor
updates), a robust critic loss, gradient clipping, a penalty on the actor's pre-tanh output,
and reward scaling for the critic.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from pomsrl.agents.action_factors import per_action_factors
from pomsrl.agents.errors import AgentConfigError, CheckpointError
from pomsrl.agents.losses import CRITIC_LOSSES
from pomsrl.agents.networks import (
    Actor,
    Critics,
    HistoryEncoding,
    HistoryWindows,
    InputStandardiser,
    history_encoding,
    soft_update,
)
from pomsrl.agents.optim import Adam
from pomsrl.agents.replay import ReplaySample
from pomsrl.agents.update_result import UpdateResult

if TYPE_CHECKING:  # agents.config reads the learners' table, which builds this module's learner (lazily,
    # but tests/test_layers.py counts every import): at run time this would close a cycle
    from pomsrl.agents.config import AgentConfig


def clip_gradients(parameters: Sequence[torch.Tensor], max_norm: float) -> None:
    """Scale the gradients so that their global L2 norm is at most ``max_norm``.

    What ``torch.nn.utils.clip_grad_norm_`` does, in three fused calls: its bookkeeping costs
    more than the arithmetic on these small networks (measured: 0.31 ms against 0.11 ms per call).
    """
    gradients = [p.grad for p in parameters if p.grad is not None]
    norm = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(gradients)))
    torch._foreach_mul_(gradients, torch.clamp(max_norm / (norm + 1e-6), max=1.0))


def target_value(target_qs: torch.Tensor, min_weight: float, dim: int) -> torch.Tensor:
    """Q'(s', a') from the target critics' values along ``dim``: their minimum (TD3's clipped double
    Q), or with ``min_weight`` < 1 its mix with their mean (``agent.target_min_weight``)."""
    lowest = target_qs.amin(dim=dim)
    if min_weight == 1.0:
        return lowest
    return min_weight * lowest + (1.0 - min_weight) * target_qs.mean(dim=dim)


def actor_penalty_weights(cfg: AgentConfig, action_dim: int) -> torch.Tensor:
    """``actor_reg`` times its per-action factors, checked against the environment's action count."""
    factors = per_action_factors("actor_reg_weights", cfg.actor_reg_weights, action_dim)
    return cfg.actor_reg * torch.tensor(factors, dtype=torch.float32)


def make_history_encoding(cfg: AgentConfig, obs_dim: int, history: int | None) -> HistoryEncoding | None:
    """``cfg.history_encoder`` for observations of ``obs_dim`` = h * d entries (None: "dense").

    h is ``history`` (the trainer's, resolved from the spec), else ``cfg.history`` where that is a number.
    """
    if cfg.history_encoder == "dense":
        return None
    h = history or cfg.history
    where = f"agent.history_encoder = {cfg.history_encoder!r}"
    if h < 1:
        raise AgentConfigError(
            f"{where} needs h to find the states in an observation: pass history= to DDPG "
            "(the trainer's h) or set agent.history to a number of states"
        )
    if obs_dim % h:
        raise AgentConfigError(f"{where}: an observation of {obs_dim} entries is not h = {h} states of equal size")
    try:
        return history_encoding(cfg.history_encoder, h, obs_dim // h)
    except ValueError as error:
        raise AgentConfigError(f"{where}: {error}") from None


class DDPG:
    """Actor, critic(s) (stacked, :class:`Critics`), their target copies and Adam optimisers.

    :param obs_dim: length of the (stacked) observation vector.
    :param action_dim: length of the action vector.
    :param cfg: network sizes, learning rates, gamma, tau and the stabilisers.
    :param history: h, states per observation, which a history encoder other than "dense" needs
        to find the states in the obs_dim = h * d entries (default: ``cfg.history``).

    With a history encoder (``cfg.history_encoder``), each batch of observations is standardised
    and then prepared for the networks once (:meth:`inputs`), for actor, critics and targets alike.
    """

    def __init__(self, obs_dim: int, action_dim: int, cfg: AgentConfig, history: int | None = None) -> None:
        self.cfg = cfg
        self.standardiser = InputStandardiser(obs_dim)
        self._standardises = False  # until statistics are set: (s - 0) / 1 would cost two passes
        self.encoding = make_history_encoding(cfg, obs_dim, history)
        width = obs_dim if self.encoding is None else self.encoding.width
        windows = self.encoding if isinstance(self.encoding, HistoryWindows) else None
        self.actor = Actor(width, action_dim, cfg.actor_hidden, windows)
        self.critics = Critics(width, action_dim, cfg.critic_hidden, 2 if cfg.twin_critics else 1, windows)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_targets = copy.deepcopy(self.critics).requires_grad_(False)
        self.actor_parameters = list(self.actor.parameters())
        self.critic_parameters = list(self.critics.parameters())
        self.actor_optimizer = Adam(self.actor_parameters, lr=cfg.actor_lr)
        self.critic_optimizer = Adam(self.critic_parameters, lr=cfg.critic_lr)
        self._targets = [*self.actor_target.parameters(), *self.critic_targets.parameters()]
        self._sources = [*self.actor_parameters, *self.critic_parameters]
        self.loss = CRITIC_LOSSES[cfg.critic_loss]
        self.action_penalty = actor_penalty_weights(cfg, action_dim)
        self.updates = 0

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """mu(s^h) in [-1, 1] for one observation (1-d) or a batch (2-d), no exploration noise."""
        batch = torch.from_numpy(np.asarray(obs, dtype=np.float32))
        if batch.ndim == 1:
            return self.actor(self.inputs(batch.unsqueeze(0)))[0].numpy()
        return self.actor(self.inputs(batch)).numpy()

    def inputs(self, obs: torch.Tensor) -> torch.Tensor:
        """What actor and critics read of a batch of observations (B, obs_dim): standardised, then prepared."""
        if self._standardises:
            obs = self.standardiser(obs)
        return obs if self.encoding is None else self.encoding.prepare(obs)

    def update(self, batch: ReplaySample) -> UpdateResult:
        """One gradient step of the critic(s), every ``policy_delay`` one of the actor and targets."""
        cfg = self.cfg
        obs = self.inputs(torch.from_numpy(batch.observations))
        actions = torch.from_numpy(batch.actions)
        rewards = torch.from_numpy(batch.rewards) * cfg.reward_scale
        next_obs = self.inputs(torch.from_numpy(batch.next_observations))
        not_done = 1.0 - torch.from_numpy(batch.terminated)
        discount = cfg.gamma if batch.discounts is None else torch.from_numpy(batch.discounts)
        weights = torch.from_numpy(batch.weights)

        # Critic: regress Q(s, a) on y = r + gamma (1 - terminated) Q'(s', mu'(s') [+ clipped noise])
        # (n-step: r summed over the m <= n steps, gamma^m and s' the state m steps on).
        with torch.no_grad():
            next_actions = self.actor_target(next_obs)
            if cfg.target_noise > 0:
                noise = (torch.randn_like(next_actions) * cfg.target_noise).clamp(
                    -cfg.target_noise_clip, cfg.target_noise_clip
                )
                next_actions = (next_actions + noise).clamp(-1.0, 1.0)
            target_q = target_value(self.critic_targets(next_obs, next_actions), cfg.target_min_weight, dim=0)
            y = rewards + discount * not_done * target_q
        td_errors = self.critics(obs, actions) - y  # (critics, B)
        critic_loss = (weights * self.loss(td_errors, cfg.huber_delta)).mean(dim=1).sum()
        self.critic_optimizer.zero_grad()
        critic_loss.backward()
        if cfg.grad_clip > 0:
            clip_gradients(self.critic_parameters, cfg.grad_clip)
        self.critic_optimizer.step()
        self.updates += 1

        actor_loss: torch.Tensor | None = None
        if self.updates % cfg.policy_delay == 0:
            # Actor: ascend Q(s, mu(s)). Gradients flow through the critic but only the actor's are
            # needed: backward(inputs=...) skips the critic's weight gradients (~15% of the step).
            pre_tanh = self.actor.pre_activation(obs)
            actor_loss = -self.critics.first(obs, torch.tanh(pre_tanh)).mean()
            if cfg.actor_reg > 0:
                actor_loss = actor_loss + (pre_tanh.square() * self.action_penalty).mean()
            self.actor_optimizer.zero_grad()
            actor_loss.backward(inputs=self.actor_parameters)
            if cfg.grad_clip > 0:
                clip_gradients(self.actor_parameters, cfg.grad_clip)
            self.actor_optimizer.step()
            # Targets trail the online networks: theta' <- tau theta + (1 - tau) theta'.
            soft_update(self._targets, self._sources, cfg.tau)
        return UpdateResult(
            critic_loss.detach(), None if actor_loss is None else actor_loss.detach(), td_errors[0].detach().numpy()
        )

    def set_input_statistics(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        """From now on, actor and critics see (s - mean) / std (``agent.input_norm``)."""
        self.standardiser.load_state_dict({"mean": mean, "std": std})
        self._standardises = not (bool((mean == 0).all()) and bool((std == 1).all()))

    def policy_state(self) -> dict[str, Any]:
        """What acting needs: the actor and the input statistics (a run's ``best.pt``)."""
        return {"actor": self.actor.state_dict(), "input": self.standardiser.state_dict()}

    def load_policy(self, policy: dict[str, Any]) -> None:
        """Load what :meth:`policy_state` saved (policies of pomsrl 0.2.0 have no input statistics)."""
        self.actor.load_state_dict(policy["actor"])
        self._load_input(policy.get("input"))

    def _load_input(self, state: dict[str, torch.Tensor] | None) -> None:
        """Input statistics as saved; none saved (before ``input_norm`` existed) means none used."""
        if state is None:
            state = {"mean": torch.zeros_like(self.standardiser.mean), "std": torch.ones_like(self.standardiser.std)}
        self.set_input_statistics(state["mean"], state["std"])

    _PARTS = ("actor", "critics", "actor_target", "critic_targets", "actor_optimizer", "critic_optimizer")

    def state_dict(self) -> dict[str, Any]:
        """Networks, targets, optimisers, input statistics and the update count (an exact resume)."""
        parts = {name: getattr(self, name).state_dict() for name in self._PARTS}
        return {**parts, "input": self.standardiser.state_dict(), "updates": self.updates}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if "weights.0" not in state["critics"]:
            raise CheckpointError(
                "this checkpoint keeps its critics as separate networks (written by pomsrl 0.2.0 or older); "
                "this version stacks them and cannot resume it. Its best policy still evaluates "
                "(`pomsrl evaluate RUN_DIR`); to train on, start a new run."
            )
        for name in self._PARTS:
            getattr(self, name).load_state_dict(state[name])
        self._load_input(state.get("input"))
        self.updates = int(state["updates"])
