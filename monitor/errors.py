"""Errors of the monitor package.

A spec error points into the text the user typed: ``line:column``, the offending line with
a caret under the bad part, and a hint that says how to fix it, because spec strings live in
scenario files where a bare "syntax error" costs the user a search.
"""

from __future__ import annotations

from pomsrl.errors import PomsrlError

_CONTEXT = 60
"""Characters of context shown on each side of the caret."""


class MonitorError(PomsrlError):
    """Base class of monitor errors."""


class SpecError(MonitorError):
    """A pSTL spec (or a derived-signal expression) is malformed or unusable here.

    :param message: what is wrong, e.g. ``"unknown signal 'vv'"``.
    :param text: the whole source text.
    :param start: offset of the first offending character in ``text``.
    :param end: offset one past the last offending character (at least ``start + 1``).
    :param hint: how to fix it; empty when the message says it all.
    """

    def __init__(self, message: str, text: str = "", start: int = 0, end: int | None = None, hint: str = "") -> None:
        self.message = message
        self.text = text
        self.start = max(0, min(start, len(text)))
        self.end = max(self.start + 1, end if end is not None else self.start + 1)
        self.hint = hint
        line_start = text.rfind("\n", 0, self.start) + 1
        line_end = text.find("\n", self.start)
        line_end = len(text) if line_end < 0 else line_end
        self.line = text.count("\n", 0, self.start) + 1
        self.column = self.start - line_start + 1
        # Long lines are clipped to a window around the caret so the message stays readable.
        clip = max(line_start, self.start - _CONTEXT)
        source_line = text[clip : min(line_end, self.start + _CONTEXT)]
        prefix = "..." if clip > line_start else ""
        width = max(1, min(self.end, line_end + 1, self.start + _CONTEXT) - self.start)
        parts = [f"{self.line}:{self.column}: {message}" if text else message]
        if text:
            parts += [f"  {prefix}{source_line}", "  " + " " * (len(prefix) + self.start - clip) + "^" * width]
        if hint:
            parts.append(f"hint: {hint}")
        super().__init__("\n".join(parts))


class SignalError(MonitorError):
    """A sample or trace lacks a signal the spec needs, or holds NaN where a number is required."""


class KernelError(MonitorError):
    """The C kernel of the online monitor could not be compiled or loaded."""


class ExportError(MonitorError):
    """A monitor cannot be exported as an FMU as asked (a name, a unit, a derived signal, a step)."""
