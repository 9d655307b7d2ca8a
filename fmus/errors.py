"""Errors of the FMU builder; each message names the file at fault and what to change."""

from pomsrl.errors import PomsrlError


class FMUBuildError(PomsrlError):
    """Building one of our FMUs from its C sources failed (the message names the file)."""
