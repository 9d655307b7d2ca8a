"""DDPG (Lillicrap et al. 2016): one update, readable top to bottom.

The agent works in the normalised action space [-1, 1]; the training loop scales actions to
the environment's bounds. Importance-sampling weights from prioritised buffers scale the
critic's squared TD errors (uniform replay passes weights of 1); the TD errors go back to the
buffer as new priorities.
"""

from __future__ import annotations

import copy
from typing import Any, NamedTuple

import numpy as np
import torch

from pomsrl.agents.config import AgentConfig
from pomsrl.agents.networks import Actor, Critic, soft_update
from pomsrl.agents.replay import ReplaySample


class UpdateResult(NamedTuple):
    """What one update reports (losses as 0-d tensors, so reading them is the caller's choice)."""

    critic_loss: torch.Tensor
    actor_loss: torch.Tensor
    td_errors: np.ndarray  # (B,) Q(s, a) - y, for the buffer's priorities


class DDPG:
    """Actor, critic, their target copies and Adam optimisers.

    :param obs_dim: length of the (stacked) observation vector.
    :param action_dim: length of the action vector.
    :param cfg: network sizes, learning rates, gamma, tau.
    """

    def __init__(self, obs_dim: int, action_dim: int, cfg: AgentConfig) -> None:
        self.cfg = cfg
        self.actor = Actor(obs_dim, action_dim, cfg.actor_hidden)
        self.critic = Critic(obs_dim, action_dim, cfg.critic_hidden)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_parameters = list(self.actor.parameters())
        # fused: one kernel per optimiser step instead of ~5 per tensor (same Adam, ~3x cheaper).
        self.actor_optimizer = torch.optim.Adam(self.actor_parameters, lr=cfg.actor_lr, fused=True)
        self.critic_optimizer = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr, fused=True)

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """mu(s^h) for one observation, in [-1, 1] (no exploration noise)."""
        return self.actor(torch.from_numpy(obs).unsqueeze(0))[0].numpy()

    def update(self, batch: ReplaySample) -> UpdateResult:
        """One gradient step of critic and actor, then the soft target update."""
        obs = torch.from_numpy(batch.observations)
        actions = torch.from_numpy(batch.actions)
        rewards = torch.from_numpy(batch.rewards)
        next_obs = torch.from_numpy(batch.next_observations)
        not_done = 1.0 - torch.from_numpy(batch.terminated)
        weights = torch.from_numpy(batch.weights)

        # Critic: regress Q(s, a) on y = r + gamma (1 - terminated) Q'(s', mu'(s')).
        with torch.no_grad():
            target_q = self.critic_target(next_obs, self.actor_target(next_obs))
            y = rewards + self.cfg.gamma * not_done * target_q
        td_errors = self.critic(obs, actions) - y
        critic_loss = (weights * td_errors.square()).mean()
        self.critic_optimizer.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_optimizer.step()

        # Actor: ascend Q(s, mu(s)). Gradients flow through the critic but only the actor's are
        # needed: backward(inputs=...) skips the critic's weight gradients (~15% of the step).
        actor_loss = -self.critic(obs, self.actor(obs)).mean()
        self.actor_optimizer.zero_grad(set_to_none=True)
        actor_loss.backward(inputs=self.actor_parameters)
        self.actor_optimizer.step()

        # Targets trail the online networks: theta' <- tau theta + (1 - tau) theta'.
        soft_update(self.actor_target, self.actor, self.cfg.tau)
        soft_update(self.critic_target, self.critic, self.cfg.tau)
        return UpdateResult(critic_loss.detach(), actor_loss.detach(), td_errors.detach().numpy())

    def state_dict(self) -> dict[str, Any]:
        """Networks, targets and optimisers (everything an exact resume needs)."""
        return {
            name: getattr(self, name).state_dict()
            for name in ("actor", "critic", "actor_target", "critic_target", "actor_optimizer", "critic_optimizer")
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name, value in state.items():
            getattr(self, name).load_state_dict(value)
