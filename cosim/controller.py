"""What drives a scenario's actions in :func:`pomsrl.cosim.simulate.run_episode`."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol


class Controller(Protocol):
    """Maps the current named signals to action values by action name, in physical units.

    Actions the result leaves out are held at 0; ``required_signals`` are checked against the
    scenario before the run starts.
    """

    required_signals: tuple[str, ...]

    def act(self, signals: Mapping[str, float]) -> dict[str, float]:
        """Return the action values by action name, in physical units."""
        ...
