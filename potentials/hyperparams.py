"""Range checks of the fit hyperparameters, shared by the config classes and the fit CLI.

Each config dataclass lists the kind of every numeric field in ``RANGES`` and calls
:func:`check_config` in ``__post_init__``, so a bad value is refused when the config is
made, before a run directory exists. (An epoch count of 0 would otherwise write an
untrained checkpoint, and -3 a run directory that refuses every later valid run.)
``python -m potentials.fit`` uses :func:`argtype` for its flags, so the same mistake
on the command line is one argparse usage line.

Example:
    >>> from potentials.causal import CausalConfig
    >>> CausalConfig(model_epochs=0)
    Traceback (most recent call last):
    ...
    confounded_envs.errors.UserError: bad CausalConfig: model_epochs must be an integer > 0, got 0
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Callable
from typing import Any, ClassVar, Protocol

from confounded_envs.argparsing import (
    finite_float,
    fraction,
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
    rate,
    unit_interval,
)
from confounded_envs.errors import UserError, is_int, is_number

__all__ = ["KINDS", "FitConfig", "argtype", "check_config"]


# kind -> (argparse type, what it means); the type also checks library values (as text).
KINDS: dict[str, tuple[Callable[[str], Any], str]] = {
    "positive_int": (positive_int, "an integer > 0"),
    "nonnegative_int": (nonnegative_int, "an integer >= 0"),
    "positive": (positive_float, "a finite number > 0"),
    "nonnegative": (nonnegative_float, "a finite number >= 0"),
    "finite": (finite_float, "a finite number"),
    "unit": (unit_interval, "a number in [0, 1]"),
    "rate": (rate, "a number in (0, 1]"),
    "fraction": (fraction, "a number in [0, 1)"),
}


class FitConfig(Protocol):
    """A fit's config: a dataclass whose ``RANGES`` maps numeric fields to :data:`KINDS`."""

    RANGES: ClassVar[dict[str, str]]
    __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]


def argtype(kind: str) -> Callable[[str], Any]:
    """The argparse ``type=`` of a field of this kind."""
    return KINDS[kind][0]


def _ok(kind: str, value: Any) -> bool:
    # The type here (a string "5" would parse); the range (and finiteness) by the argtype.
    if not (is_int(value) if kind.endswith("_int") else is_number(value)):
        return False
    try:
        argtype(kind)(str(value))
    except argparse.ArgumentTypeError:
        return False
    return True


def check_config(cfg: Any) -> None:
    """Raise :class:`UserError` naming every field of ``cfg`` outside its range.

    ``cfg`` is a dataclass with ``RANGES: ClassVar[dict[str, str]]`` (field -> kind of
    :data:`KINDS`); a field whose value is None (an optional setting) is not checked.
    """
    bad = []
    for f in dataclasses.fields(cfg):
        kind, value = cfg.RANGES.get(f.name), getattr(cfg, f.name)
        if kind is not None and value is not None and not _ok(kind, value):
            bad.append(f"{f.name} must be {KINDS[kind][1]}, got {value!r}")
    if bad:
        raise UserError(f"bad {type(cfg).__name__}: " + "; ".join(bad))
