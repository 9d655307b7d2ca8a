"""Critic losses on importance-weighted TD errors.

The table is read by :mod:`pomsrl.agents.config` for its names, and a config must load without
torch, so torch is imported when a loss is computed (the update has loaded it by then).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch


def _squared(td: torch.Tensor, delta: float) -> torch.Tensor:
    return td.square()


def _huber(td: torch.Tensor, delta: float) -> torch.Tensor:
    import torch
    from torch.nn import functional

    return functional.huber_loss(td, torch.zeros_like(td), reduction="none", delta=delta)


CRITIC_LOSSES: dict[str, Callable[[torch.Tensor, float], torch.Tensor]] = {"mse": _squared, "huber": _huber}
"""Per-sample loss of a TD error by the name ``agent.critic_loss``; the update weights and averages it."""
