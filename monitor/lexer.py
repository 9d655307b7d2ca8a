"""Tokens of the pSTL text syntax (one regular expression, positions kept for carets)."""

from __future__ import annotations

import re
from dataclasses import dataclass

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


@dataclass(frozen=True)
class Token:
    """One token: ``kind`` is 'number', 'name', 'keyword', an operator symbol, or 'end'."""

    kind: str
    text: str
    start: int
    end: int


def tokenize(text: str) -> list[Token]:
    """Split ``text`` into tokens, ending with an 'end' token; SpecError on a stray character."""
    tokens: list[Token] = []
    position = 0
    length = len(text)
    while position < length:
        match = _TOKEN.match(text, position)
        if match is None:
            char = text[position]
            raise SpecError(f"unexpected character {char!r}", text, position,
                            hint="a spec uses signal names, numbers, + - * / ^, comparisons "
                                 "> < >= <=, parentheses, [a, b] intervals and word operators")
        kind = match.lastgroup or ""
        if kind != "ws":
            word = match.group()
            if kind == "name" and word in KEYWORDS:
                kind = "keyword"
            elif kind == "op":
                kind = word
            tokens.append(Token(kind, word, position, match.end()))
        position = match.end()
    tokens.append(Token("end", "", length, length))
    return tokens
