"""The experiments' error: a run that could not start or results that cannot be aggregated."""

from pomsrl.errors import PomsrlError


class ExperimentError(PomsrlError):
    """An experiment could not run or its results cannot be aggregated."""
