"""Tokens of the pSTL text syntax (one regular expression, positions kept for carets)."""

from __future__ import annotations

import re
from typing import NamedTuple

from pomsrl.monitor.errors import SpecError

# Word operators and their canonical names; the single letters are the paper's aliases.
KEYWORDS = {
    "not": "not",
    "and": "and",
    "or": "or",
    "historically": "historically",
    "H": "historically",
    "A": "historically",
    "once": "once",
    "O": "once",
    "P": "once",
    "since": "since",
    "S": "since",
    "prev": "prev",
    "scale": "scale",
    "inf": "inf",
}

# Future-time operators users may reach for out of habit: named in the error hint.
FUTURE_OPERATORS = {"always", "eventually", "until", "next", "G", "F", "U", "X"}

# One match per token: leading whitespace, then number | name | operator | any other
# character (reported as a stray). findall() returns plain tuples, the cheapest form.
_TOKEN = re.compile(
    r"(\s*)(?:"
    r"((?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?)"
    r"|([A-Za-z_][A-Za-z0-9_]*)"
    r"|(->|>=|<=|==|!=|&&|\|\||[<>+\-*/^()\[\],:!&|~=])"
    r"|(\S))"
)

SYMBOL_HINTS = {
    "==": "equality atoms are not supported; use two inequalities, e.g. 'x >= 1 and x <= 1'",
    "!=": "use 'not (...)' for negation",
    "!": "use the word 'not'",
    "~": "use the word 'not'",
    "&&": "use the word 'and'",
    "&": "use the word 'and'",
    "||": "use the word 'or'",
    "|": "use the word 'or'",
    "=": "comparisons are '>', '<', '>=', '<='",
}


class Token(NamedTuple):
    """One token: ``kind`` is 'number', 'name', 'keyword', an operator symbol, or 'end'."""

    kind: str
    text: str
    start: int
    end: int


def tokenize(text: str) -> list[Token]:
    """Split ``text`` into tokens, ending with an 'end' token; SpecError on a stray character."""
    tokens: list[Token] = []
    append = tokens.append
    position = 0
    for space, number, name, operator, stray in _TOKEN.findall(text):
        position += len(space)
        if number:
            word, kind = number, "number"
        elif name:
            word, kind = name, "keyword" if name in KEYWORDS else "name"
        elif operator:
            word, kind = operator, operator
        else:
            raise SpecError(
                f"unexpected character {stray!r}",
                text,
                position,
                hint="a spec uses signal names, numbers, + - * / ^, comparisons "
                "> < >= <=, parentheses, [a, b] intervals and word operators",
            )
        append(Token(kind, word, position, position + len(word)))
        position += len(word)
    append(Token("end", "", len(text), len(text)))
    return tokens
