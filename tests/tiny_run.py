"""The smallest training config that still trains for real: tiny networks on the default task.

Tests that need finished runs in seconds (comparisons, resumption, evaluation of a run folder)
write it with the ``[train]`` settings their check needs.
"""

from __future__ import annotations

NETWORKS = """seed = 0

[env]
id = "pomsrl.carfollowing:pomsrl/CarFollowing-v0"

[agent]
actor_hidden = [16, 16]
critic_hidden = [16, 16]
batch_size = 32
"""


def tiny_config(**train: int | bool) -> str:
    """The tiny config's TOML with these ``[train]`` values (TOML literals: ints and booleans)."""
    lines = [f"{key} = {str(value).lower() if isinstance(value, bool) else value}" for key, value in train.items()]
    return NETWORKS + "\n[train]\n" + "\n".join(lines) + "\n"
