"""Errors of the agents package; each message names the offending key, file or value and the fix."""

from pomsrl.errors import PomsrlError


class AgentError(PomsrlError):
    """Base class of errors raised by agents, replay buffers and the training loop."""


class AgentConfigError(AgentError):
    """A training configuration (TOML or dataclass) has an unknown key, a bad value or a contradiction."""


class ReplayError(AgentError):
    """A replay buffer was used wrongly (sampling an empty buffer, bad indices, mismatched shapes)."""


class CheckpointError(AgentError):
    """A checkpoint is missing, corrupt or was written by an incompatible configuration."""


class TrainingDivergedError(AgentError):
    """A loss became NaN or infinite; training stopped and the last good checkpoint was kept."""


class MissingRobustnessError(AgentError):
    """The algorithm needs ``info["rho"]`` from the environment but the environment does not report it."""
