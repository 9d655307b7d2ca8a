"""What drives a scenario's actions in :func:`pomsrl.cosim.simulate.run_episode`, and the unit check.

A controller writes physical values (an IDM writes accelerations in m/s2). Written into an action
that is something else (a throttle fraction in [-1, 1]), -5.3 m/s2 becomes a full brake, and
nothing would say so. So a controller states the unit of every action it writes
(:attr:`Controller.drives`), a scenario states the unit of each action (``unit`` in
``[actions.NAME]``), and :func:`check_action_units` refuses a pair that disagrees.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol

from pomsrl.cosim.errors import ScenarioError
from pomsrl.cosim.scenario import Action

UNIT_ALIASES: Mapping[str, str] = {
    "m/s^2": "m/s2",
    "m/s²": "m/s2",
    "m s-2": "m/s2",
    "m.s-2": "m/s2",
    "m s-1": "m/s",
    "m.s-1": "m/s",
    "radian": "rad",
    "": "1",
    "-": "1",
}
"""Spellings of one unit that the check treats as equal (FMI's ``unit`` attributes vary)."""


class Controller(Protocol):
    """Maps the current named signals to action values by action name, in physical units.

    Actions the result leaves out are held at 0; ``required_signals`` are checked against the
    scenario before the run starts.
    """

    required_signals: tuple[str, ...]

    def act(self, signals: Mapping[str, float]) -> dict[str, float]:
        """Return the action values by action name, in physical units."""
        ...


def canonical_unit(unit: str) -> str:
    """``unit`` with the spellings of :data:`UNIT_ALIASES` folded together."""
    text = unit.strip()
    return UNIT_ALIASES.get(text, text)


def check_action_units(controller: str, drives: Mapping[str, str], actions: Mapping[str, Action]) -> None:
    """Refuse to let ``controller`` write an action whose declared unit is not the one it writes.

    :param controller: the controller's name, for the message.
    :param drives: action name -> the unit the controller writes it in.
    :param actions: the scenario's actions; those the controller does not write are held at 0.
    """
    problems = []
    for name, unit in drives.items():
        action = actions.get(name)
        if action is None:
            continue
        what = f"{action.quantity} " if action.quantity else ""
        if action.unit is None:
            problems.append(
                f"[actions.{name}] declares no unit, and {controller!r} writes it in {unit}: add "
                f'unit = "{unit}" to [actions.{name}] if that is what the action is'
            )
        elif canonical_unit(action.unit) != canonical_unit(unit):
            problems.append(
                f"{controller!r} writes action {name!r} in {unit}, but [actions.{name}] is {what}in "
                f"{action.unit}; keep the action in {unit} and map it onto the FMU's input with a target "
                "expression (docs/scenarios.md, 'Third-party FMUs'), or choose another controller"
            )
    if problems:
        raise ScenarioError(f"controller {controller!r} cannot drive this scenario: " + "; ".join(problems))
