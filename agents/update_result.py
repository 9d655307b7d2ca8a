"""What one learner update reports, in a module of its own without torch.

Both the learners' table (:mod:`pomsrl.agents.learners`, which a config reads and so must load
without torch) and the learners themselves (:mod:`pomsrl.agents.ddpg`) name it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:
    import numpy as np
    import torch


class UpdateResult(NamedTuple):
    """What one update reports (losses as 0-d tensors, so reading them is the caller's choice)."""

    critic_loss: torch.Tensor
    actor_loss: torch.Tensor | None  # None on updates without an actor step (policy_delay > 1)
    td_errors: np.ndarray  # (B,) Q(s, a) - y of the first critic, for the buffer's priorities
