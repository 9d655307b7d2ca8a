"""Scenarios shipped with the co-simulation engine that belong to no case-study package.

``cosim/scenarios/`` holds them (package data of ``pomsrl.cosim``); today the cart-pole
(``cartpole.toml``, on pomsrl's CartPole FMU). The car-following scenarios live with their case
study (``pomsrl.carfollowing``).
"""

from __future__ import annotations

from pathlib import Path

from pomsrl.cosim.errors import ScenarioError

SCENARIOS_DIR = Path(__file__).resolve().parent / "scenarios"
CARTPOLE_SCENARIO = SCENARIOS_DIR / "cartpole.toml"
"""gymnasium's CartPole-v1 as a scenario: one CartPole FMU, a force action, gymnasium's termination."""


def shipped_scenarios() -> dict[str, Path]:
    """The shipped scenario files by name (file name without ``.toml``)."""
    return {path.stem: path for path in sorted(SCENARIOS_DIR.glob("*.toml"))}


def shipped_scenario(name: str) -> Path:
    """The file of a shipped scenario, or a ScenarioError listing the names."""
    scenarios = shipped_scenarios()
    if name not in scenarios:
        raise ScenarioError(f"no shipped scenario {name!r} in {SCENARIOS_DIR}; shipped: {', '.join(scenarios)}")
    return scenarios[name]
