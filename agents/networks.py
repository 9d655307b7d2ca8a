"""Actor and critic MLPs and the soft (Polyak) target update."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import nn
from torch.nn import functional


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
        # The layers' parameters in a plain list: calling the nn.Sequential and its modules costs
        # more than the products on networks this small (the same tensors, so loading, copying
        # and optimising the modules' parameters is seen here).
        self._layers = [(layer.weight, layer.bias) for layer in self.net if isinstance(layer, nn.Linear)]

    def pre_activation(self, obs: torch.Tensor) -> torch.Tensor:
        """The output before tanh (regularised to keep the actor off saturation)."""
        x = obs
        for weight, bias in self._layers[:-1]:
            x = functional.linear(x, weight, bias).relu()
        weight, bias = self._layers[-1]
        return functional.linear(x, weight, bias)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.pre_activation(obs))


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
        # Indexing a ParameterList costs ~15 us (a module attribute lookup); the layers are read
        # ~17 times per update, so they are also kept as a plain list of the same tensors.
        self._layers = list(zip(self.weights, self.biases))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q_i(s, a) of every critic: shape (count, batch)."""
        (weight, bias), *rest = self._layers
        x = torch.baddbmm(bias, torch.cat([obs, action], dim=1).expand(len(weight), -1, -1), weight)
        for weight, bias in rest:
            x = torch.baddbmm(bias, x.relu(), weight)
        return x.squeeze(2)

    def first(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q_1(s, a) alone, shape (batch,): the critic the actor ascends (TD3 uses the first).

        The input layer is applied as s W_s + a W_a rather than to the concatenation, so that the
        actor's gradient, which needs d/da only, skips the product with the wide s^h part.
        """
        (weight, bias), *rest = self._layers
        n_obs = obs.shape[1]
        x = torch.addmm(torch.addmm(bias[0], obs, weight[0, :n_obs]), action, weight[0, n_obs:])
        for weight, bias in rest:
            x = torch.addmm(bias[0], x.relu(), weight[0])
        return x.squeeze(1)


INPUT_NORMS = ("none", "warmup")
"""Where the input statistics come from: nowhere (mean 0, std 1), or the warm-up's states."""

MIN_STD = 1e-3
"""Smallest input standard deviation used for standardising (observation units)."""


class InputStandardiser(nn.Module):
    """(s - mean) / std with fixed statistics kept as buffers, so a saved policy carries them.

    Applied once to a batch before actor and critics see it (an update standardises s and s'
    once, not once per network: at h = 41 each pass over the batch costs about a matrix product).
    """

    mean: torch.Tensor
    std: torch.Tensor

    def __init__(self, obs_dim: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(obs_dim))
        self.register_buffer("std", torch.ones(obs_dim))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return (obs - self.mean) / self.std


def input_statistics(states: np.ndarray, history: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-entry mean and standard deviation of stacked observations from single ``states`` (N, d).

    The d statistics repeat h times (an h-stack is h states). A standard deviation below
    :data:`MIN_STD` is raised to it: a feature constant during the warm-up (a car that never
    moved sideways) must not turn a later small change into a huge input.
    """
    flat = states.reshape(len(states), -1).astype(np.float64)
    mean, std = flat.mean(axis=0), np.maximum(flat.std(axis=0), MIN_STD)
    return (
        torch.tensor(np.tile(mean, history), dtype=torch.float32),
        torch.tensor(np.tile(std, history), dtype=torch.float32),
    )


@torch.no_grad()
def soft_update(targets: Sequence[torch.Tensor], sources: Sequence[torch.Tensor], tau: float) -> None:
    """theta' <- tau theta + (1 - tau) theta' for every pair of parameters (paper eq. 15).

    One fused call over all tensors (``lerp`` computes theta' + tau (theta - theta')); the
    caller lists the parameters once, since walking the modules costs more than the update.
    """
    torch._foreach_lerp_(list(targets), list(sources), tau)
