"""No input string crashes or hangs the parser: >= 10^5 random and mutated strings.

A seeded generator loop (not hypothesis: 10^5 examples must take seconds). Every string
either parses, and then prints to text that parses back to the same AST, or raises a
SpecError whose caret lies inside the text; any other exception fails the test.
"""

from __future__ import annotations

import random

from pomsrl import monitor
from pomsrl.carfollowing.defaults import PAPER_SPEC
from pomsrl.monitor.lexer import tokenize

SEEDS = [
    PAPER_SPEC,
    "(a > 0) since[0.1, 0.5] (b - c <= 2 * a ^ 2)",
    "not prev (x >= -1.5e-3) -> H[1, inf] O (y < x / 3)",
    "P[0:1] (a > b) or A (c < 1) and S",
    "once[0, 2]((v - 15 <= 0) and historically(d_f > 1.0*v + v^2/16))",
    "H[0, 2](scale[15](d_f > d_f_safe) and not scale[0.85](x < -0.85) or O scale[1e-3](a >= b))",
]
ALPHABET = list("ab_xyz019.eE+-*/^()[],:<>=!&|~ \n\t$#\"'\\") + ["\u00e9", "\u2264", "\x00"]
WORDS = [
    "and",
    "or",
    "not",
    "->",
    "since",
    "once",
    "historically",
    "prev",
    "H",
    "A",
    "O",
    "P",
    "S",
    "inf",
    "[0, 2]",
    "[2, 1]",
    "(",
    ")",
    "[",
    "]",
    ">",
    "<",
    ">=",
    "1e999",
    "^",
    "-",
    "always",
    "x",
    "0.1",
    ",",
    "(((",
    ")))",
    "scale",
    "scale[2]",
    "scale[0]",
]


def _random_string(rng: random.Random) -> str:
    if rng.random() < 0.5:
        return "".join(rng.choice(ALPHABET) for _ in range(rng.randint(0, 30)))
    return " ".join(rng.choice(WORDS) for _ in range(rng.randint(0, 10)))


def _mutate(rng: random.Random, text: str) -> str:
    chars = list(text)
    for _ in range(rng.randint(1, 4)):
        roll = rng.random()
        position = rng.randint(0, len(chars))
        if roll < 0.3 and chars:
            del chars[min(position, len(chars) - 1)]
        elif roll < 0.6:
            chars[position:position] = list(rng.choice(WORDS + ALPHABET))
        elif roll < 0.8 and chars:
            chars[min(position, len(chars) - 1)] = rng.choice(ALPHABET)
        else:  # duplicate or nest a slice
            start = rng.randint(0, len(chars))
            piece = chars[start : start + rng.randint(1, 12)]
            chars[position:position] = piece * rng.randint(1, 3)
    return "".join(chars)


def _check(text: str) -> bool:
    try:
        formula = monitor.parse(text)
    except monitor.SpecError as error:
        assert 0 <= error.start <= len(text) and error.end > error.start, (text, str(error))
        assert error.line >= 1 and error.column >= 1
        return False
    printed = str(formula)
    assert monitor.parse(printed) == formula, (text, printed)
    return True


def test_parser_survives_1e5_random_and_mutated_strings():
    rng = random.Random(20261213)
    parsed = 0
    for i in range(100_000):
        text = _random_string(rng) if i % 2 else _mutate(rng, rng.choice(SEEDS))
        parsed += _check(text)
    # The mutations must reach both outcomes, or the fuzzer tests nothing.
    assert 1_000 < parsed < 99_000


def test_pathological_nesting_and_lengths():
    for text in [
        "(" * 200_000,
        "not " * 50_000,
        "-" * 100_000 + "a > 0",
        "a > 0 and " * 20_000 + "a > 0",
        "once[0,1]" * 10_000 + "(a > 0)",
        "a" * 1_000_000 + " > 0",
        "1" * 400 + " > a",
        "(a > 0" + ")" * 1000,
        "not " * 48 + "scale[2](a > 0)",
        "not " * 49 + "scale[2](a > 0)",
        "scale[2](" * 100 + "a > 0" + ")" * 100,
    ]:
        _check(text)
    assert len(tokenize("a " * 10_000)) == 10_001
