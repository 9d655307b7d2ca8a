"""The code written in README.md and docs/*.md, read as the tests that run it see it.

Every fenced block has a language; what a test does with it depends on that language and on
``<!-- doc-test: ... -->`` markers (HTML comments, invisible on the rendered page) on the
lines right above the fence:

- ``sh`` runs as a bash script in a fresh folder; ``python`` runs as a script there too;
  ``toml`` must parse; ``text`` (diagrams, sample output, grammar) is left alone.
- ``<!-- doc-test: skip REASON -->`` keeps a block from running; the reason is required and
  says why (a command that cannot run here says so next to it, on the page's source).
- ``<!-- doc-test: replace "OLD" "NEW" -->`` (repeatable) runs a short-budget variant: the
  text OLD becomes NEW, ``{repo}`` in NEW the checkout and ``{tmp}`` the block's folder.
- ``<!-- doc-test: synopsis -->``: the block shows usage (``[--seed N]``, placeholders in
  capitals); each ``pomsrl`` line must name real subcommands and real options.
- ``<!-- doc-test: shells -->``: each command runs in a shell of its own, as the page tells a
  reader to: all but the last are services, started in order, each waited for until it
  prints its ``ready`` line; the last runs in the foreground; then the services are stopped
  and must end cleanly.

Inline code spans that start with ``pomsrl `` are checked like synopsis lines, so a renamed
option cannot linger in prose either.
"""

from __future__ import annotations

import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PAGES = (REPO / "README.md", *sorted((REPO / "docs").glob("*.md")))
LANGUAGES = ("sh", "python", "toml", "text", "json5", "yaml")
"""The languages a block may declare: an unlabelled block could hide a command."""

_FENCE = re.compile(r"^```([\w-]*)[^\n]*\n(.*?)^```[ \t]*$", re.M | re.S)
_MARKER = re.compile(r"^<!--\s*doc-test:\s*(\w+)\s*(.*?)\s*-->\s*$")
_INLINE = re.compile(r"(?<!`)`(pomsrl [^`\n]+)`(?!`)")


@dataclass(frozen=True)
class Block:
    """One fenced block of a page, with the markers written above it."""

    page: Path
    line: int
    language: str
    text: str
    markers: tuple[tuple[str, str], ...] = field(default=())

    @property
    def name(self) -> str:
        """``docs/protocol.md:22``: where a reader finds it."""
        return f"{self.page.relative_to(REPO)}:{self.line}"

    def marker(self, kind: str) -> str | None:
        """The argument of the first marker of ``kind``, or None."""
        return next((argument for name, argument in self.markers if name == kind), None)

    def runnable_text(self, tmp: Path) -> str:
        """The block with its ``replace`` markers applied (the short-budget variant)."""
        text = self.text
        for kind, argument in self.markers:
            if kind != "replace":
                continue
            old, new = shlex.split(argument)
            if old not in text:
                raise ValueError(f"{self.name}: replace marker's {old!r} is not in the block")
            text = text.replace(old, new.replace("{repo}", str(REPO)).replace("{tmp}", str(tmp)))
        return text


def blocks(page: Path) -> list[Block]:
    """The fenced blocks of ``page`` in order, each with its markers."""
    source = page.read_text(encoding="utf-8")
    found = []
    for match in _FENCE.finditer(source):
        line = source.count("\n", 0, match.start()) + 1
        above = source[: match.start()].splitlines()
        markers = []
        while above and (marker := _MARKER.match(above[-1])):
            markers.append((marker.group(1), marker.group(2)))
            above.pop()
        found.append(Block(page, line, match.group(1), match.group(2), tuple(reversed(markers))))
    return found


def all_blocks() -> list[Block]:
    """Every fenced block of README.md and docs/*.md."""
    return [block for page in PAGES for block in blocks(page)]


def inline_commands(page: Path) -> list[tuple[int, str]]:
    """``(line, text)`` of every inline code span of ``page`` that starts with ``pomsrl ``."""
    source = _FENCE.sub(lambda match: "\n" * match.group(0).count("\n"), page.read_text(encoding="utf-8"))
    found = []
    for number, line in enumerate(source.splitlines(), start=1):
        found.extend((number, match.group(1)) for match in _INLINE.finditer(line))
    return found


def commands(text: str) -> list[str]:
    """The shell commands of a block: comments dropped, continued and quoted lines joined."""
    found: list[str] = []
    pending = ""
    for line in text.splitlines():
        if not pending and (not line.strip() or line.lstrip().startswith("#")):
            continue
        pending = f"{pending}\n{line}" if pending else line
        if pending.endswith("\\"):
            pending = pending[:-1]
            continue
        try:
            shlex.split(pending, comments=True)
        except ValueError:  # an open quote: the command goes on on the next line
            continue
        found.append(pending.strip())
        pending = ""
    if pending:
        raise ValueError(f"unfinished command at the end of the block: {pending!r}")
    return found
