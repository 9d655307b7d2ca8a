"""Actor and critic MLPs, the encoders of the h-history, and the soft (Polyak) target update."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional

from pomsrl.agents.choices import HISTORY_ENCODERS

CONV_KERNEL, CONV_STRIDE, CONV_CHANNELS = 9, 8, 16
"""The "conv" encoder: windows of 9 states (0.8 s at dt 0.1 s) every 8 states (neighbours share
one state), each mapped to 16 features by the same linear layer and a ReLU. At h = 41, d = 8:
5 windows of 72 entries, 5,760 multiply-adds per sample and network, and the MLP's first layer
reads 88 inputs (80 features, the newest state) instead of 328: 11,392 multiply-adds in all
against the dense layer's 20,992. (Windows of 5 states every 4 with 8 features cost fewer, 8,832,
but took longer: a product with 8 output columns runs at a quarter of the speed of one with 16.)"""

POOL_BLOCK = 4
"""The "pool" encoder: the newest state in full and the mean of each block of 4 older states
(0.4 s at dt 0.1 s). At h = 41, d = 8 the MLP reads 88 inputs instead of 328."""


@dataclass(frozen=True)
class HistoryWindows:
    """The "conv" encoder: a strided temporal convolution over s^h, written as matrix products.

    Windows of ``kernel`` states start every ``stride`` states and the last ends at the newest
    state, so together they cover the whole history; where h does not fit (h - kernel not a
    multiple of stride, or h < kernel) the oldest state is repeated in front, as the history
    itself is padded at an episode's start. :meth:`prepare` lays a batch out as its windows once
    per batch (B, windows * kernel * d), which every network then reads as a (B * windows,
    kernel * d) matrix: the encoder is one product with weights (kernel * d, channels) shared by
    all windows, and K stacked encoders (twin critics, packed seeds) one batched product.

    :param history: h, states per observation (at least 2: one state has no history to summarise).
    :param state_dim: d, entries per state.
    """

    history: int
    state_dim: int
    kernel: int = CONV_KERNEL
    stride: int = CONV_STRIDE
    channels: int = CONV_CHANNELS

    def __post_init__(self) -> None:
        if self.history < 2:
            raise ValueError(f"a history encoder needs h >= 2 states, got h = {self.history}")
        if self.state_dim < 1 or self.channels < 1 or not 1 <= self.stride <= self.kernel:
            raise ValueError(f"invalid history windows {self}")

    @property
    def windows(self) -> int:
        """Windows per observation: ceil((h - kernel) / stride) + 1 (5 at h = 41)."""
        return -(-max(self.history - self.kernel, 0) // self.stride) + 1

    @property
    def pad(self) -> int:
        """Copies of the oldest state put in front so that the windows tile the history (0 at h = 41)."""
        return self.kernel + (self.windows - 1) * self.stride - self.history

    @property
    def window_size(self) -> int:
        """Entries one window reads, the encoder's fan-in: kernel * d."""
        return self.kernel * self.state_dim

    @property
    def width(self) -> int:
        """Entries of a prepared observation: windows * kernel * d."""
        return self.windows * self.window_size

    @property
    def features(self) -> int:
        """What the MLP reads: every window's channels, then the newest state (windows * channels + d)."""
        return self.windows * self.channels + self.state_dim

    def prepare(self, obs: torch.Tensor) -> torch.Tensor:
        """The windows of a batch (B, h * d), oldest first, one row per observation: (B, windows * kernel * d)."""
        batch, d = obs.shape[0], self.state_dim
        if self.pad:
            states = obs.reshape(batch, self.history, d)
            obs = torch.cat([states[:, :1].expand(batch, self.pad, d), states], dim=1).reshape(batch, -1)
        return obs.contiguous().unfold(1, self.window_size, self.stride * d).reshape(batch, self.width)

    def split(self, prepared: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A prepared batch as its windows (B * windows, kernel * d) and newest states (B, d), both views."""
        return prepared.view(-1, self.window_size), prepared[:, -self.state_dim :]


@dataclass(frozen=True)
class HistoryPooling:
    """The "pool" encoder: the newest state in full after the means of blocks of older states.

    The h - 1 states before the newest one are cut into blocks of ``block`` states from the newest
    side (the oldest state repeated in front where h - 1 is not a multiple of it); each block
    becomes the mean of its states. A fixed linear map without parameters, applied once per batch
    (:meth:`prepare`): actor, critics and their targets are plain MLPs on the (blocks + 1) * d
    entries, so K stacked networks stack as today's MLPs do.

    :param history: h, states per observation (at least 2).
    :param state_dim: d, entries per state.
    """

    history: int
    state_dim: int
    block: int = POOL_BLOCK

    def __post_init__(self) -> None:
        if self.history < 2:
            raise ValueError(f"a history encoder needs h >= 2 states, got h = {self.history}")
        if self.state_dim < 1 or self.block < 1:
            raise ValueError(f"invalid history pooling {self}")

    @property
    def blocks(self) -> int:
        """Blocks of older states: ceil((h - 1) / block) (10 at h = 41)."""
        return -(-(self.history - 1) // self.block)

    @property
    def width(self) -> int:
        """Entries of a prepared observation, what the MLP reads: (blocks + 1) * d."""
        return (self.blocks + 1) * self.state_dim

    def prepare(self, obs: torch.Tensor) -> torch.Tensor:
        """The block means, oldest first, then the newest state: (B, h * d) -> (B, (blocks + 1) * d)."""
        batch, d = obs.shape[0], self.state_dim
        older = obs.reshape(batch, self.history, d)[:, :-1]
        pad = self.blocks * self.block - (self.history - 1)
        if pad:
            older = torch.cat([older[:, :1].expand(batch, pad, d), older], dim=1)
        means = older.reshape(batch, self.blocks, self.block, d).mean(dim=2)
        return torch.cat([means.reshape(batch, -1), obs[:, -d:]], dim=1)


HistoryEncoding = HistoryWindows | HistoryPooling


def history_encoding(name: str, history: int, state_dim: int) -> HistoryEncoding | None:
    """The encoder ``name`` (one of :data:`~pomsrl.agents.choices.HISTORY_ENCODERS`) for h states of
    d entries; None for "dense"."""
    if name == "dense":
        return None
    if name == "conv":
        return HistoryWindows(history, state_dim)
    if name == "pool":
        return HistoryPooling(history, state_dim)
    raise ValueError(f"unknown history encoder {name!r}; choose one of {', '.join(HISTORY_ENCODERS)}")


def mlp(sizes: Sequence[int]) -> nn.Sequential:
    """Linear layers with ReLU between them."""
    layers: list[nn.Module] = []
    for i, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(fan_in, fan_out))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """mu(s^h): a deterministic action in [-1, 1]^action_dim (tanh output).

    With ``windows`` (the "conv" encoder) it reads prepared observations
    (:meth:`HistoryWindows.prepare`, ``obs_dim`` = their width) and its MLP the ReLU of one linear
    layer ``encoder`` (kernel * d -> channels) on every window, then the newest state; without,
    its MLP reads the observation itself (parameters and keys those of the plain MLP, ``net.*``).
    """

    def __init__(
        self, obs_dim: int, action_dim: int, hidden: Sequence[int], windows: HistoryWindows | None = None
    ) -> None:
        super().__init__()
        self.windows = _check_width(windows, obs_dim)
        self.net = mlp([obs_dim if windows is None else windows.features, *hidden, action_dim])
        # The layers' parameters in a plain list: calling the nn.Sequential and its modules costs
        # more than the products on networks this small (the same tensors, so loading, copying
        # and optimising the modules' parameters is seen here).
        self._layers = [(layer.weight, layer.bias) for layer in self.net if isinstance(layer, nn.Linear)]
        if windows is not None:
            self.encoder = nn.Linear(windows.window_size, windows.channels)

    def pre_activation(self, obs: torch.Tensor) -> torch.Tensor:
        """The output before tanh (regularised to keep the actor off saturation)."""
        x = obs
        if self.windows is not None:
            windows, newest = self.windows.split(obs)
            features = functional.linear(windows, self.encoder.weight, self.encoder.bias).relu()
            x = torch.cat([features.view(len(obs), -1), newest], dim=1)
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

    With ``windows`` (the "conv" encoder, prepared observations as for :class:`Actor`) each critic
    has its own encoder, stacked the same way: ``encoder_weight`` (count, kernel * d, channels) and
    ``encoder_bias`` (count, 1, channels); its MLP reads the features, the newest state, the action.
    """

    def __init__(
        self, obs_dim: int, action_dim: int, hidden: Sequence[int], count: int, windows: HistoryWindows | None = None
    ) -> None:
        super().__init__()
        self.windows = _check_width(windows, obs_dim)
        sizes = [(obs_dim if windows is None else windows.features) + action_dim, *hidden, 1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            bound = fan_in**-0.5
            self.weights.append(nn.Parameter(torch.empty(count, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(count, 1, fan_out).uniform_(-bound, bound)))
        # Indexing a ParameterList costs ~15 us (a module attribute lookup); the layers are read
        # ~17 times per update, so they are also kept as a plain list of the same tensors.
        self._layers = list(zip(self.weights, self.biases))
        if windows is not None:
            self.encoder_weight = _uniform((count, windows.window_size, windows.channels), windows.window_size)
            self.encoder_bias = _uniform((count, 1, windows.channels), windows.window_size)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q_i(s, a) of every critic: shape (count, batch)."""
        (weight, bias), *rest = self._layers
        count = len(weight)
        if self.windows is None:
            x = torch.baddbmm(bias, torch.cat([obs, action], dim=1).expand(count, -1, -1), weight)
        else:
            windows, newest = self.windows.split(obs)
            features = torch.baddbmm(self.encoder_bias, windows.expand(count, -1, -1), self.encoder_weight).relu()
            inputs = [features.view(count, len(obs), -1), newest.expand(count, -1, -1), action.expand(count, -1, -1)]
            x = torch.baddbmm(bias, torch.cat(inputs, dim=2), weight)
        for weight, bias in rest:
            x = torch.baddbmm(bias, x.relu(), weight)
        return x.squeeze(2)

    def first(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q_1(s, a) alone, shape (batch,): the critic the actor ascends (TD3 uses the first).

        The input layer is applied as s W_s + a W_a rather than to the concatenation, so that the
        actor's gradient, which needs d/da only, skips the product with the wide s^h part (and, with
        the "conv" encoder, the encoder's).
        """
        (weight, bias), *rest = self._layers
        if self.windows is not None:
            windows, newest = self.windows.split(obs)
            features = torch.addmm(self.encoder_bias[0], windows, self.encoder_weight[0]).relu()
            obs = torch.cat([features.view(len(obs), -1), newest], dim=1)
        n_obs = obs.shape[1]
        x = torch.addmm(torch.addmm(bias[0], obs, weight[0, :n_obs]), action, weight[0, n_obs:])
        for weight, bias in rest:
            x = torch.addmm(bias[0], x.relu(), weight[0])
        return x.squeeze(1)


def _check_width(windows: HistoryWindows | None, obs_dim: int) -> HistoryWindows | None:
    if windows is not None and windows.width != obs_dim:
        raise ValueError(f"{windows} reads prepared observations of {windows.width} entries, not {obs_dim}")
    return windows


def _uniform(shape: tuple[int, ...], fan_in: int) -> nn.Parameter:
    """A parameter uniform in +-1/sqrt(fan_in), as ``nn.Linear`` initialises its weights and biases."""
    bound = fan_in**-0.5
    return nn.Parameter(torch.empty(shape).uniform_(-bound, bound))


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
