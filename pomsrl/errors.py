"""The root of every exception pomsrl raises on purpose.

Each package derives its own family from :class:`PomsrlError` so that a caller can
catch "anything pomsrl refused" in one place, and the command line can print the
message (which always says what was wrong, where, and how to fix it) without a
traceback. :func:`check_known_keys` writes the one message for keys a table may not have.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Iterable, Sequence


class PomsrlError(Exception):
    """Base class of all errors raised by pomsrl for bad input or failed runs."""


def check_known_keys(
    table: Iterable[str],
    known: Sequence[str],
    where: str,
    error_type: Callable[[str], Exception],
    what: str = "key",
) -> None:
    """Refuse the keys of ``table`` that are not in ``known``: one message names them all, where
    they are, the valid ones and, for a misspelling, the close match.

    ``unknown config key(s) sead in the top level; valid keys: algo, seed, ...; did you mean 'seed'?``

    :param table: the keys given (a TOML table, keyword arguments).
    :param known: the valid keys, in the order the message lists them.
    :param where: where the table is, read after the names ("in [agent]", "of reward 'paper'"); "" for none.
    :param error_type: what is raised (the caller's family of :class:`PomsrlError`), with the message.
    :param what: what a key is called there ("config key", "car-following option"); its last word,
        plural, names the valid ones.
    """
    unknown = sorted(set(table) - set(known))
    if not unknown:
        return
    place = f" {where}" if where else ""
    noun = what.split()[-1]
    message = f"unknown {what}(s) {', '.join(unknown)}{place}; valid {noun}s: {', '.join(known)}"
    raise error_type(message + _close_matches(unknown, known))


def _close_matches(unknown: Sequence[str], known: Sequence[str]) -> str:
    """'; did you mean ...?' for the unknown names that look like a known one ("" for none)."""
    matches = {name: difflib.get_close_matches(name, known, n=1) for name in unknown}
    found = {name: close[0] for name, close in matches.items() if close}
    if not found:
        return ""
    if len(unknown) == 1:
        return f"; did you mean {found[unknown[0]]!r}?"
    return "; did you mean " + ", ".join(f"{close!r} for {name}" for name, close in found.items()) + "?"
