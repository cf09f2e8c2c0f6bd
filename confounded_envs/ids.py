"""The confounded-ID grammar: ``Confounded<base>-mask<i>[_<j>...]``, both ways.

A module of its own, below the registry and the checkpoints (both use it), so that
neither imports the other for it. It imports only ``masks`` (the suffix's spelling).
"""

from __future__ import annotations

import re

import gymnasium as gym

from confounded_envs.masks import mask_from_suffix, mask_to_suffix

__all__ = ["confounded_id", "parse_confounded_id"]


def confounded_id(base_id: str, mask: tuple[int, ...] | list[int]) -> str:
    """``("Hopper-v5", (5, 6))`` -> ``"ConfoundedHopper-v5-mask5_6"``."""
    return f"Confounded{base_id}-mask{mask_to_suffix(mask)}"


# The suffix as mask_to_suffix writes it: indices joined by "_" (so "mask_" is no match).
_CONFOUNDED_ID = re.compile(r"^Confounded(?P<base>.+)-mask(?P<suffix>[0-9]+(?:_[0-9]+)*)$")


def parse_confounded_id(env_id: str) -> tuple[str, tuple[int, ...]] | None:
    """The inverse of :func:`confounded_id`: ``(base ID, mask)``, or None for other IDs.

    A registered ID answers from its spec (the kwargs ``gym.make`` will use), so an ID
    registered under a custom name still parses; otherwise the name is read.

    Example:
        >>> parse_confounded_id("ConfoundedHopper-v5-mask5_6")
        ('Hopper-v5', (5, 6))
        >>> parse_confounded_id("Hopper-v5") is None
        True
    """
    spec = gym.registry.get(env_id)
    kwargs = (spec.kwargs or {}) if spec is not None else {}
    if "base_id" in kwargs and "mask" in kwargs:
        return str(kwargs["base_id"]), tuple(int(i) for i in kwargs["mask"])
    m = _CONFOUNDED_ID.match(env_id)
    return (m.group("base"), mask_from_suffix(m.group("suffix"))) if m else None
