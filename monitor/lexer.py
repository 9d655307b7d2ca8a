"""Tokens of the pSTL text syntax (one regular expression, positions kept for carets)."""

from __future__ import annotations

import re
from typing import NamedTuple

from monitor.errors import SpecError

# Word operators and their canonical names; the single letters are the paper's aliases.
KEYWORDS = {
    "not": "not", "and": "and", "or": "or",
    "historically": "historically", "H": "historically", "A": "historically",
    "once": "once", "O": "once", "P": "once",
    "since": "since", "S": "since",
    "prev": "prev",
    "inf": "inf",
}

# Future-time operators users may reach for out of habit: named in the error hint.
FUTURE_OPERATORS = {"always", "eventually", "until", "next", "G", "F", "U", "X"}

_TOKEN = re.compile(
    r"(?P<ws>\s+)"
    r"|(?P<number>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)"
    r"|(?P<name>[A-Za-z_][A-Za-z0-9_]*)"
    r"|(?P<op>->|>=|<=|==|!=|&&|\|\||[<>+\-*/^()\[\],:!&|~=])"
    r"|(?P<bad>.)",
    re.DOTALL,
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
    for match in _TOKEN.finditer(text):
        kind = match.lastgroup
        if kind == "ws":
            continue
        word = match.group()
        if kind == "bad":
            raise SpecError(f"unexpected character {word!r}", text, match.start(),
                            hint="a spec uses signal names, numbers, + - * / ^, comparisons "
                                 "> < >= <=, parentheses, [a, b] intervals and word operators")
        if kind == "name" and word in KEYWORDS:
            kind = "keyword"
        elif kind == "op":
            kind = word
        tokens.append(Token(kind, word, match.start(), match.end()))
    tokens.append(Token("end", "", len(text), len(text)))
    return tokens
