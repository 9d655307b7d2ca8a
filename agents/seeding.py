"""Seeds and random-generator states: one place for every source of randomness in a run.

Training episode ``i`` resets the environment with a seed derived from (run seed, i), and
evaluation episode ``j`` with one derived from (eval seed, j) through a different spawn key, so
the two sets never overlap and an episode is reproducible on its own, also after a resume.
The episode seeds need no torch (an evaluation of baselines never loads it); the functions on
torch's generator import it.
"""

from __future__ import annotations

import random
from typing import Any

import numpy as np

_TRAIN, _EVAL, _COMPONENTS = 0, 1, 2


def set_random_seed(seed: int) -> None:
    """Seed python, numpy's legacy global generator and torch (network initialisation)."""
    import torch

    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def _derive(*key: int) -> int:
    return int(np.random.SeedSequence(list(key)).generate_state(1)[0])


def train_episode_seed(seed: int, episode: int) -> int:
    """Environment reset seed of training episode ``episode`` (0-based)."""
    return _derive(seed, _TRAIN, episode)


def eval_episode_seed(eval_seed: int, episode: int) -> int:
    """Environment reset seed of evaluation episode ``episode``: the same in every evaluation."""
    return _derive(eval_seed, _EVAL, episode)


def component_seed(seed: int, name: str) -> int:
    """Seed of one component's own generator (noise, replay, warm-up actions)."""
    return _derive(seed, _COMPONENTS, *name.encode())


def global_rng_states() -> dict[str, Any]:
    """States of python's, numpy's global and torch's generators (for checkpoints)."""
    import torch

    return {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}


def set_global_rng_states(states: dict[str, Any]) -> None:
    import torch

    random.setstate(states["python"])
    np.random.set_state(states["numpy"])
    torch.set_rng_state(states["torch"])
