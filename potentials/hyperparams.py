"""Range checks of the fit hyperparameters, shared by the config classes and the fit CLI.

Each config dataclass lists the kind of every numeric field in ``RANGES`` and calls
:func:`check_config` in ``__post_init__``, so a bad value is refused when the config is
made, before a run directory exists. (An epoch count of 0 would otherwise write an
untrained checkpoint, and -3 a run directory that refuses every later valid run.)
``python -m potentials.fit`` makes its flags with
:func:`confounded_envs.config_fields.add_field_flags`, so the same mistake on the command
line is one argparse usage line. The mechanism is :mod:`confounded_envs.config_fields`'s
(the benchmark's configs use it too); this module names the fit configs' protocol.

Example:
    >>> from potentials.causal import CausalConfig
    >>> CausalConfig(model_epochs=0)
    Traceback (most recent call last):
    ...
    confounded_envs.errors.UserError: bad CausalConfig: model_epochs must be an integer > 0, got 0
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, Protocol

from confounded_envs.config_fields import KINDS, argtype, check_config

__all__ = ["KINDS", "FitConfig", "argtype", "check_config"]


class FitConfig(Protocol):
    """A fit's config: a dataclass whose ``RANGES`` maps numeric fields to :data:`KINDS`."""

    RANGES: ClassVar[dict[str, str]]
    __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]
