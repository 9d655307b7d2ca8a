"""Errors of the safe-distance derivations (``monitor.safety``).

One family so a caller can tell "the safe-distance parameters or their build were
refused" apart from spec errors of the monitor; the root is :class:`PomsrlError` so the
command line prints the message without a traceback.
"""

from pomsrl.errors import PomsrlError


class SafeDistanceError(PomsrlError):
    """Bad safe-distance parameters, an unknown variant, or a failed build of the fast path."""
