"""Errors of the case study that no engine raises: a shipped file that does not exist."""

from pomsrl.errors import PomsrlError


class CarFollowingError(PomsrlError):
    """A scenario or training config named by the user is neither a file nor a shipped one."""
