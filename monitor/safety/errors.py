"""Errors of the safe-distance derivations (``monitor.safety``).

Part of the monitor's family (:class:`~monitor.errors.MonitorError`, itself a
:class:`~pomsrl.errors.PomsrlError`), so a caller can catch "the monitor refused" in one
place, or tell "the safe-distance parameters or their build were refused" apart from a
spec error; the command line prints the message without a traceback.
"""

from pomsrl.monitor.errors import MonitorError


class SafeDistanceError(MonitorError):
    """Bad safe-distance parameters, an unknown variant, or a failed build of the fast path."""
