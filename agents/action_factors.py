"""Config values given per action (``agent.actor_reg_weights``, ``agent.noise_weights``).

A config is written before its environment exists, so the count of such a list is checked
only when the action space is known: here, with one message for every key.
"""

from __future__ import annotations

from pomsrl.agents.errors import AgentConfigError


def per_action_factors(key: str, factors: tuple[float, ...], action_dim: int) -> tuple[float, ...]:
    """``factors`` (``agent.<key>``), or 1 for every action where empty, refused if their count is
    not the environment's action count."""
    if not factors:
        return (1.0,) * action_dim
    if len(factors) != action_dim:
        raise AgentConfigError(
            f"agent.{key} has {len(factors)} values but the environment has {action_dim} actions: "
            f"give one factor per action, in the order of the action space, or leave it out"
        )
    return factors
