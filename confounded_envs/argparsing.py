"""argparse pieces shared by every command line here: range-checked types, the help
layout and the one-line usage error.

- The ``type=`` callables raise ``ArgumentTypeError``, which argparse turns into
  ``prog: error: argument --steps: must be an integer > 0, got '-5'``.
- :class:`OneLineErrorParser` prints that line alone (no usage dump) and exits 2.
- :class:`DefaultsHelpFormatter` shows a flag's default only where there is one.

Example:
    >>> positive_int("3")
    3
    >>> unit_interval("0.99")
    0.99
    >>> p = OneLineErrorParser(prog="demo", formatter_class=DefaultsHelpFormatter)
    >>> _ = p.add_argument("--steps", type=positive_int, default=10, help="steps")
    >>> p.parse_args(["--steps", "4"]).steps
    4
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import NoReturn

__all__ = [
    "THREADS_HELP",
    "DefaultsHelpFormatter",
    "add_threads_flag",
    "add_register_flag",
    "OneLineErrorParser",
    "finite_float",
    "fraction",
    "nonnegative_float",
    "nonnegative_int",
    "open_unit_interval",
    "positive_float",
    "positive_int",
    "rate",
    "unit_interval",
]


class OneLineErrorParser(argparse.ArgumentParser):
    """A usage error is one line, ``prog: error: ...``, and exit 2 (no usage dump)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows a flag's default only when there is one: not for required flags, switches,
    or defaults of None or empty (which would print "(default: None)")."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        no_default = (
            action.required
            or not action.option_strings
            or default is None
            or default is False  # a switch (store_true)
            or default == argparse.SUPPRESS
            or (isinstance(default, (list, tuple)) and not default)
        )
        return text if no_default or "%(default)" in text else text + " (default: %(default)s)"


THREADS_HELP = (
    "torch CPU threads; 1 is the fastest on a shared or busy machine (2 threads on a "
    "loaded 2-core machine ran SAC 7-10x slower than 1); raise it on an idle many-core one"
)


def add_threads_flag(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--threads`` (default 1) for every command that trains: one owner of the rule."""
    p.add_argument("--threads", type=positive_int, default=1, help=THREADS_HELP)


def add_register_flag(p: argparse.ArgumentParser, action: str) -> None:
    """``--register [REGISTRY]`` (no value: the user registry); ``action`` says what it does."""
    p.add_argument(
        "--register",
        nargs="?",
        const="user",
        default=None,
        metavar="REGISTRY",
        help=f"{action} a registry file (no value: the user registry)",
    )


def _int(text: str, ok: Callable[[int], bool], what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
    if not ok(value):
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
    return value


def _float(text: str, ok: Callable[[float], bool], what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
    if not (math.isfinite(value) and ok(value)):
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An integer > 0 (steps, episodes, batch sizes, threads, epochs)."""
    return _int(text, lambda v: v > 0, "an integer > 0")


def nonnegative_int(text: str) -> int:
    """An integer >= 0 (warm-up steps, seeds)."""
    return _int(text, lambda v: v >= 0, "an integer >= 0")


def finite_float(text: str) -> float:
    """Any finite number (no nan or inf)."""
    return _float(text, lambda v: True, "a finite number")


def positive_float(text: str) -> float:
    """A finite number > 0 (learning rates, scales)."""
    return _float(text, lambda v: v > 0, "a finite number > 0")


def nonnegative_float(text: str) -> float:
    """A finite number >= 0 (weight decays, penalty weights)."""
    return _float(text, lambda v: v >= 0, "a finite number >= 0")


def unit_interval(text: str) -> float:
    """A number in [0, 1] (discounts)."""
    return _float(text, lambda v: 0 <= v <= 1, "a number in [0, 1]")


def open_unit_interval(text: str) -> float:
    """A number strictly between 0 and 1 (confidence levels: 0 and 1 give no interval)."""
    return _float(text, lambda v: 0 < v < 1, "a number in (0, 1)")


def rate(text: str) -> float:
    """A number in (0, 1] (Polyak rates: 0 would never update the targets)."""
    return _float(text, lambda v: 0 < v <= 1, "a number in (0, 1]")


def fraction(text: str) -> float:
    """A number in [0, 1) (held-out shares: 1 would leave nothing to train on)."""
    return _float(text, lambda v: 0 <= v < 1, "a number in [0, 1)")
