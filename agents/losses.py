"""Critic losses on importance-weighted TD errors."""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch.nn import functional

CRITIC_LOSSES: dict[str, Callable[[torch.Tensor, float], torch.Tensor]] = {
    "mse": lambda td, delta: td.square(),
    "huber": lambda td, delta: functional.huber_loss(td, torch.zeros_like(td), reduction="none", delta=delta),
}
"""Per-sample loss of a TD error by the name ``agent.critic_loss``; the update weights and averages it."""
