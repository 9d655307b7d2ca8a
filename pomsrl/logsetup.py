"""One meaning of ``-v`` for every pomsrl process: what pomsrl does, not what its libraries do.

Matplotlib, fmpy, torch and Zenoh log plenty at INFO and DEBUG (matplotlib's font manager
alone wrote 226 of 243 lines of ``pomsrl -vv simulate``), so a user who asks pomsrl for more
detail would drown in theirs. The count of ``-v`` therefore raises pomsrl's own loggers first
and the rest of the world only when asked for everything:

=========  ==================  ==================
verbosity  ``pomsrl.*``         everyone else
=========  ==================  ==================
0          WARNING              WARNING
1 (-v)     INFO                 WARNING
2 (-vv)    DEBUG                WARNING
3 (-vvv)   DEBUG                DEBUG
=========  ==================  ==================

A spawned child process (the cosim service's FMU child) calls :func:`configure` with the
count its parent was given, so both log alike.
"""

from __future__ import annotations

import logging

FORMAT = "%(levelname)s %(name)s: %(message)s"


def levels(verbosity: int) -> tuple[int, int]:
    """The levels of pomsrl's loggers and of every other logger for ``verbosity`` times ``-v``."""
    own = {0: logging.WARNING, 1: logging.INFO}.get(verbosity, logging.DEBUG)
    others = logging.DEBUG if verbosity >= 3 else logging.WARNING
    return own, others


def configure(verbosity: int) -> None:
    """Send log records to stderr at the levels :func:`levels` gives for ``verbosity``."""
    own, others = levels(verbosity)
    if not logging.getLogger().handlers:  # a host that logs already (pytest, a notebook) keeps its own setup
        logging.basicConfig(level=others, format=FORMAT)
    logging.getLogger("pomsrl").setLevel(own)
