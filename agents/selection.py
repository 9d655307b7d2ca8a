"""Choosing the policy a run reports: the best validations, confirmed on fresh episodes.

A run validates its policy every ``eval_every`` steps on the same few episodes and keeps the
best one. Among many near-equal candidates that pick overfits those episodes (the winner's
curse): validating rrs-sddpg seed 4 twice as often picked a policy that never collided on its 20
validation episodes and collided on a test episode (docs/agents.md). So the run keeps the
``confirm_candidates`` policies with the best validation returns and, at the end, scores each
again on ``confirm_episodes`` episodes that no validation saw (root seed ``confirm_seed``); the
best confirmed return becomes ``best.pt``. A screening stage, then a confirmation stage that
decides on the larger, independent sample; the test episodes stay untouched by either.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


@dataclass
class Candidate:
    """A policy saved at a validation: its step, its validation row and ``DDPG.policy_state()``."""

    step: int
    validation: dict[str, float]
    policy: dict[str, Any]

    @property
    def score(self) -> float:
        return float(self.validation["return_mean"])

    def state(self) -> dict[str, Any]:
        return {"step": self.step, "validation": dict(self.validation), "policy": self.policy}

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> Candidate:
        return cls(int(state["step"]), dict(state["validation"]), state["policy"])


class Candidates:
    """The ``keep`` best validated policies so far (ties: the earlier one stays ahead).

    :param keep: how many to keep; 1 keeps only the best, which is then chosen without confirmation.
    """

    def __init__(self, keep: int) -> None:
        self.keep = keep
        self.best: list[Candidate] = []

    def offer(self, step: int, validation: dict[str, float], policy: dict[str, Any]) -> None:
        """Keep this policy if it is among the ``keep`` best validations (a deep copy: the actor trains on)."""
        score = float(validation["return_mean"])
        if any(candidate.step == step for candidate in self.best):  # validated again after a resume
            return
        if len(self.best) == self.keep and score <= self.best[-1].score:
            return
        self.best.append(Candidate(step, dict(validation), copy.deepcopy(policy)))
        self.best.sort(key=lambda candidate: -candidate.score)  # stable: equal scores keep their order
        del self.best[self.keep :]

    def state(self) -> list[dict[str, Any]]:
        return [candidate.state() for candidate in self.best]

    def load(self, state: list[dict[str, Any]]) -> None:
        self.best = [Candidate.from_state(entry) for entry in state]


def confirm(
    candidates: list[Candidate], score: Callable[[Candidate], dict[str, float]]
) -> tuple[Candidate, float | None]:
    """Score every candidate with ``score`` (its policy on the confirmation episodes: a summary with
    ``return_mean``); return the best one and its confirmed return (ties: the better validation).

    A single candidate is returned unscored (confirmed return None): there is nothing to choose.
    """
    if len(candidates) == 1:
        return candidates[0], None
    returns = [score(candidate)["return_mean"] for candidate in candidates]
    best = max(returns)
    return candidates[returns.index(best)], best
