"""The root of every exception pomsrl raises on purpose.

Each package derives its own family from :class:`PomsrlError` so that a caller can
catch "anything pomsrl refused" in one place, and the command line can print the
message (which always says what was wrong, where, and how to fix it) without a
traceback.
"""


class PomsrlError(Exception):
    """Base class of all errors raised by pomsrl for bad input or failed runs."""
