"""argparse ``type=`` callables that check a value's range, so a bad flag is one usage line.

argparse turns the ``ArgumentTypeError`` raised here into
``prog: error: argument --steps: must be an integer > 0, got '-5'`` and exit 2.

Example:
    >>> positive_int("3")
    3
    >>> unit_interval("0.99")
    0.99
"""

from __future__ import annotations

import argparse
import math

__all__ = [
    "positive_int",
    "nonnegative_int",
    "positive_float",
    "finite_float",
    "unit_interval",
    "open_unit_interval",
]


def _number(text: str, kind: type, what: str) -> float:
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
    if kind is float and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An integer > 0 (steps, episodes, batch sizes, threads, epochs)."""
    value = int(_number(text, int, "an integer > 0"))
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be an integer > 0, got {text!r}")
    return value


def nonnegative_int(text: str) -> int:
    """An integer >= 0 (warm-up steps, seeds)."""
    value = int(_number(text, int, "an integer >= 0"))
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}")
    return value


def finite_float(text: str) -> float:
    """Any finite number (no nan or inf)."""
    return float(_number(text, float, "a finite number"))


def positive_float(text: str) -> float:
    """A finite number > 0 (learning rates, scales)."""
    value = _number(text, float, "a finite number > 0")
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return float(value)


def unit_interval(text: str) -> float:
    """A number in [0, 1] (discounts, confidence levels, fractions)."""
    value = _number(text, float, "a number in [0, 1]")
    if not 0 <= value <= 1:
        raise argparse.ArgumentTypeError(f"must be a number in [0, 1], got {text!r}")
    return float(value)


def open_unit_interval(text: str) -> float:
    """A number strictly between 0 and 1 (confidence levels: 0 and 1 give no interval)."""
    value = _number(text, float, "a number in (0, 1)")
    if not 0 < value < 1:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1), got {text!r}")
    return float(value)
