"""Actor and critic MLPs and the soft (Polyak) target update."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn


def mlp(sizes: Sequence[int]) -> nn.Sequential:
    """Linear layers with ReLU between them."""
    layers: list[nn.Module] = []
    for i, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(fan_in, fan_out))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """mu(s^h): a deterministic action in [-1, 1]^action_dim (tanh output)."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: Sequence[int]) -> None:
        super().__init__()
        self.net = mlp([obs_dim, *hidden, action_dim])

    def pre_activation(self, obs: torch.Tensor) -> torch.Tensor:
        """The output before tanh (regularised to keep the actor off saturation)."""
        return self.net(obs)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(obs))


class Critics(nn.Module):
    """``count`` critics Q_i(s^h, a), each its own MLP, evaluated together layer by layer.

    The state and the normalised action are concatenated at the input. The critics' weights are
    stacked, (count, fan_in, fan_out) per layer, so that one batched matrix product serves all of
    them: TD3's twin critics as two separate networks cost twice the calls, and on networks this
    small a call's overhead exceeds its arithmetic (the stacked pair updates 15% faster,
    ``benchmarks/ddpg_update.py``). Initialised as ``nn.Linear`` is: weights and biases uniform in
    +-1/sqrt(fan_in).
    """

    def __init__(self, obs_dim: int, action_dim: int, hidden: Sequence[int], count: int) -> None:
        super().__init__()
        sizes = [obs_dim + action_dim, *hidden, 1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            bound = fan_in**-0.5
            self.weights.append(nn.Parameter(torch.empty(count, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(count, 1, fan_out).uniform_(-bound, bound)))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q_i(s, a) of every critic: shape (count, batch)."""
        inputs = torch.cat([obs, action], dim=1).expand(len(self.weights[0]), -1, -1)
        x = torch.baddbmm(self.biases[0], inputs, self.weights[0])
        for i in range(1, len(self.weights)):  # (slicing a ParameterList builds a new module: slow)
            x = torch.baddbmm(self.biases[i], x.relu(), self.weights[i])
        return x.squeeze(2)

    def first(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q_1(s, a) alone, shape (batch,): the critic the actor ascends (TD3 uses the first).

        The input layer is applied as s W_s + a W_a rather than to the concatenation, so that the
        actor's gradient, which needs d/da only, skips the product with the wide s^h part.
        """
        weight, n_obs = self.weights[0][0], obs.shape[1]
        x = torch.addmm(torch.addmm(self.biases[0][0], obs, weight[:n_obs]), action, weight[n_obs:])
        for i in range(1, len(self.weights)):
            x = torch.addmm(self.biases[i][0], x.relu(), self.weights[i][0])
        return x.squeeze(1)


@torch.no_grad()
def soft_update(targets: Sequence[torch.Tensor], sources: Sequence[torch.Tensor], tau: float) -> None:
    """theta' <- tau theta + (1 - tau) theta' for every pair of parameters (paper eq. 15).

    One fused call over all tensors (``lerp`` computes theta' + tau (theta - theta')); the
    caller lists the parameters once, since walking the modules costs more than the update.
    """
    torch._foreach_lerp_(list(targets), list(sources), tau)
