"""Errors of the co-simulation package; each message names the file, instance or variable."""

from pomsrl.errors import PomsrlError


class CosimError(PomsrlError):
    """Base class of co-simulation errors."""


class ScenarioError(CosimError):
    """The system description (scenario TOML) is malformed or refers to something that does not exist."""


class FMULoadError(CosimError):
    """An FMU file is missing, corrupt, of the wrong kind, or has no binary for this platform."""


class FMUStepError(CosimError):
    """An FMU refused a call or produced a non-finite value during a run.

    :param instance: name of the instance in the scenario.
    :param time: simulation time at which the call was made.
    """

    def __init__(self, message: str, *, instance: str, time: float) -> None:
        super().__init__(message)
        self.instance = instance
        self.time = time
