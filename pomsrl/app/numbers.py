"""Checked numbers for command-line flags: argparse types that refuse what the commands cannot use.

``type=int`` takes ``-3`` for a seed and ``type=float`` takes ``nan`` for a timeout; these types
turn such values into argparse's own one-line usage error, naming the flag and the allowed range.
Use: ``parser.add_argument("--episodes", type=positive_int)``.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import TypeVar

N = TypeVar("N", int, float)

MAX_SEED = 2**63 - 1
"""Largest seed: what TOML and the run's config.toml can hold."""


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _checked(parse: Callable[[str], N], accept: Callable[[N], bool], expected: str) -> Callable[[str], N]:
    """An argparse type: ``parse`` the text, then refuse a value ``accept`` rejects as not ``expected``."""

    def convert(text: str) -> N:
        value = parse(text)
        if not accept(value):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    return convert


positive_int = _checked(_integer, lambda v: v >= 1, "a whole number >= 1")
"""A whole number >= 1 (episodes, workers)."""
non_negative_int = _checked(_integer, lambda v: v >= 0, "a whole number >= 0")
"""A whole number >= 0."""
seed = _checked(_integer, lambda v: 0 <= v <= MAX_SEED, f"a seed in [0, {MAX_SEED}]")
"""A seed: a whole number in [0, 2**63 - 1] (``1e23`` is not one)."""
finite_float = _number
"""Any finite number (no nan, no inf)."""
non_negative_float = _checked(_number, lambda v: v >= 0, "a finite number >= 0")
"""A finite number >= 0 (a timeout where 0 means off, a size limit)."""
positive_float = _checked(_number, lambda v: v > 0, "a finite number > 0")
"""A finite number > 0 (a lifetime, a period)."""
fraction = _checked(_number, lambda v: 0 <= v <= 1, "a number in [0, 1]")
"""A finite number in [0, 1] (a probability such as --inject-stale)."""
