"""Learners by name: what the training loop needs of one, and the table ``agent.learner`` reads.

A learner owns the networks and their optimisation; the :class:`~pomsrl.agents.training.Trainer`
owns everything else (environments, replay, noise, schedule, checkpoints). What the trainer calls
is :class:`Learner`: act on a batch of observations, update from a replay minibatch (the TD errors
go back to the buffer as priorities), take input statistics at the end of the warm-up, and save
and load its policy (``best.pt``, candidates) and its whole state (the checkpoint, for an exact
resume). :data:`LEARNERS` holds each by the name ``[agent] learner`` takes, with the factory that
builds it and, optionally, the one that batches K of them into a pack (:mod:`pomsrl.agents.pack`).
``"ddpg"`` (:class:`~pomsrl.agents.ddpg.DDPG`, TD3's options included) is the learner of all four
algorithms; another package registers its own with :func:`register_learner`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, cast

import numpy as np

from pomsrl.agents.errors import AgentConfigError
from pomsrl.agents.replay import ReplaySample
from pomsrl.agents.update_result import UpdateResult

if TYPE_CHECKING:
    # agents.config imports this table for its choice of learners, and a config must load without
    # torch (a baseline-only `pomsrl evaluate` never needs it: ~1.8 s of imports): the built-in
    # learner's module loads when one is built
    import torch

    from pomsrl.agents.config import AgentConfig
    from pomsrl.agents.ddpg import DDPG
    from pomsrl.agents.packed import PackedUpdateResult

__all__ = [
    "Learner",
    "PackedLearner",
    "LearnerEntry",
    "LEARNERS",
    "UpdateResult",
    "register_learner",
    "make_learner",
    "pack_factory",
]


class Learner(Protocol):
    """What :class:`~pomsrl.agents.training.Trainer` calls of its learner (actions in [-1, 1])."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic policy on one observation (1-d) or a batch (2-d), no exploration noise."""
        ...

    def update(self, batch: ReplaySample) -> UpdateResult:
        """One update from a minibatch (``batch.weights``: importance-sampling weights, 1 for uniform replay)."""
        ...

    def set_input_statistics(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        """The per-entry mean and std of the warm-up's observations (``agent.input_norm = "warmup"``)."""
        ...

    def policy_state(self) -> dict[str, Any]:
        """What acting needs (``best.pt`` and the kept candidates)."""
        ...

    def load_policy(self, policy: dict[str, Any]) -> None: ...

    def state_dict(self) -> dict[str, Any]:
        """Everything an exact resume needs (networks, optimisers, counters)."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


class PackedLearner(Protocol):
    """K learners of one config updated as one (:class:`~pomsrl.agents.pack.PackTrainer`); member k's
    state and policy in the formats of the single learner, so a member's checkpoint is a run's."""

    def act(self, observations: np.ndarray) -> np.ndarray: ...
    def update(self, batch: ReplaySample) -> PackedUpdateResult: ...
    def act_member(self, k: int, obs: np.ndarray) -> np.ndarray: ...
    def member_policy_state(self, k: int) -> dict[str, Any]: ...
    def load_member_policy(self, k: int, policy: dict[str, Any]) -> None: ...
    def member_state_dict(self, k: int) -> dict[str, Any]: ...
    def load_member_state_dict(self, k: int, state: dict[str, Any]) -> None: ...
    def member_rng_state(self, k: int) -> torch.Tensor: ...
    def set_member_rng_state(self, k: int, state: torch.Tensor) -> None: ...
    def set_member_input_statistics(self, k: int, mean: torch.Tensor, std: torch.Tensor) -> None: ...


LearnerFactory = Callable[[int, int, "AgentConfig", int], Learner]
"""Builds a learner from (obs_dim, action_dim, the agent config, h: states per observation)."""
PackFactory = Callable[[Sequence[Learner], Sequence["torch.Generator"]], PackedLearner]
"""Batches K freshly built learners (one per seed) into one, each with its noise generator."""


@dataclass(frozen=True)
class LearnerEntry:
    """A registered learner: how to build one, and how to pack K (None: its seeds train one by one)."""

    build: LearnerFactory
    pack: PackFactory | None = None


LEARNERS: dict[str, LearnerEntry] = {}
"""Registered learners by the name ``[agent] learner`` takes."""


def register_learner(name: str, build: LearnerFactory, pack: PackFactory | None = None) -> None:
    """Make ``[agent] learner = name`` train with ``build(obs_dim, action_dim, cfg.agent, h)``."""
    LEARNERS[name] = LearnerEntry(build, pack)


def _entry(name: str) -> LearnerEntry:
    if name not in LEARNERS:
        raise AgentConfigError(f"unknown learner {name!r}; registered: {', '.join(LEARNERS) or 'none'}")
    return LEARNERS[name]


def make_learner(name: str, obs_dim: int, action_dim: int, cfg: AgentConfig, history: int) -> Learner:
    """The learner registered as ``name``, refused with the registered ones if unknown."""
    return _entry(name).build(obs_dim, action_dim, cfg, history)


def pack_factory(name: str) -> PackFactory:
    """How the learner ``name`` packs K runs; refused, naming the way out, if it cannot."""
    pack = _entry(name).pack
    if pack is None:
        raise AgentConfigError(
            f"learner {name!r} has no packed variant: train its seeds one by one (--seed N, not --seeds)"
        )
    return pack


def _ddpg(obs_dim: int, action_dim: int, cfg: AgentConfig, history: int) -> Learner:
    from pomsrl.agents.ddpg import DDPG

    return DDPG(obs_dim, action_dim, cfg, history=history)


def _packed_ddpg(members: Sequence[Learner], generators: Sequence[torch.Generator]) -> PackedLearner:
    from pomsrl.agents.packed import PackedDDPG

    return PackedDDPG.from_members(cast("list[DDPG]", list(members)), generators)


register_learner("ddpg", _ddpg, _packed_ddpg)
