"""The four algorithms by name: each one a preset of defaults plus the check that a config is it.

The one table of algorithm names (:data:`ALGORITHMS`); the command line's help, the
comparisons and the claims of the paper (:mod:`pomsrl.app.experiments`) read it from here. It
imports nothing heavy, so the command line can list the names without loading torch. Which
learner trains an algorithm is a config key of its own (``agent.learner``,
:mod:`pomsrl.agents.learners`); all four are DDPG, differing in what it learns from
(:mod:`pomsrl.agents.config` has the table).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the checks read a RunConfig; agents.config imports this table
    from pomsrl.agents.config import RunConfig


@dataclass(frozen=True)
class Algorithm:
    """Defaults an algorithm sets and the check that a configuration is that algorithm."""

    defaults: Mapping[str, Mapping[str, Any] | Any]
    check: Callable[[RunConfig], str | None]


def _shaping(cfg: RunConfig, wanted: bool) -> str | None:
    if wanted and cfg.eta <= 0:
        return f"reward shaping needs eta > 0, the config sets eta = {cfg.eta}"
    if not wanted and cfg.eta != 0:
        return f"no reward shaping means eta = 0, the config sets eta = {cfg.eta}"
    return None


def _replay(cfg: RunConfig, rper: bool) -> str | None:
    if rper and cfg.replay.kind != "rper":
        return f'it replays with replay.kind = "rper", the config sets {cfg.replay.kind!r}'
    if not rper and cfg.replay.kind == "rper":
        return 'replay.kind = "rper" belongs to rper-sddpg / pom-sddpg'
    return None


def _plain_state(cfg: RunConfig) -> str | None:
    if cfg.agent.history != 1:
        return f"the h-history belongs to pom-sddpg; agent.history must be 1, is {cfg.agent.history}"
    return None


BASELINE = "ddpg"
"""Plain DDPG: the algorithm of a config that names none, and the one the others are compared with."""

ALGORITHMS: dict[str, Algorithm] = {
    BASELINE: Algorithm({}, lambda c: _shaping(c, False) or _replay(c, False) or _plain_state(c)),
    "rrs-sddpg": Algorithm({"eta": 1.0}, lambda c: _shaping(c, True) or _replay(c, False) or _plain_state(c)),
    "rper-sddpg": Algorithm(
        {"replay": {"kind": "rper", "alpha": 0.7, "beta0": 0.5}},
        lambda c: _shaping(c, False) or _replay(c, True) or _plain_state(c),
    ),
    "pom-sddpg": Algorithm(
        {"eta": 1.0, "replay": {"kind": "rper", "alpha": 0.7, "beta0": 0.5}, "agent": {"history": 0}},
        lambda c: _shaping(c, True) or _replay(c, True),
    ),
}
"""The algorithms by the name ``algo`` (and ``pomsrl train --algo``) takes, the baseline first."""
