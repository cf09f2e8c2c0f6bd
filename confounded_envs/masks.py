"""Masks: which observation dimensions are hidden from the agent.

This is the one place that defines masks. The environments (``MaskObservation``)
and the offline data path (``potentials.transitions``) both go through it, so the
visible/hidden split of a dataset is exactly the one the agent sees online.

A mask is a sorted tuple of 0-based indices into the base environment's
observation vector. In environment IDs it is written joined by ``_``:
``ConfoundedHopper-v5-mask5_6`` hides dims 5 and 6 of ``Hopper-v5``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from confounded_envs.errors import UserError

__all__ = ["Mask", "validate_mask", "mask_from_suffix", "mask_to_suffix"]


def validate_mask(mask: Iterable[int], obs_dim: int) -> tuple[int, ...]:
    """Check ``mask`` against an observation of ``obs_dim`` dims and return it sorted.

    Raises:
        UserError: (a ValueError) on an empty mask, a non-integer, an index outside
            ``[0, obs_dim - 1]``, a duplicate, or a mask that hides every dim.
    """
    dims = list(mask)
    if not dims:
        raise UserError("mask is empty: name at least one observation dim to hide.")
    for d in dims:
        if isinstance(d, bool) or not isinstance(d, (int, np.integer)):
            raise UserError(f"mask entries must be integers, got {d!r} in {dims}.")
    bad = [int(d) for d in dims if not 0 <= d < obs_dim]
    if bad:
        raise UserError(
            f"mask {dims} has indices {bad} outside the valid range 0..{obs_dim - 1} "
            f"(the base observation has {obs_dim} dims)."
        )
    if len(set(dims)) != len(dims):
        dup = sorted({int(d) for d in dims if dims.count(d) > 1})
        raise UserError(f"mask {dims} repeats indices {dup}; each dim may be hidden once.")
    if len(dims) >= obs_dim:
        raise UserError(
            f"mask {dims} hides all {obs_dim} observation dims; leave at least one of "
            f"0..{obs_dim - 1} visible."
        )
    return tuple(sorted(int(d) for d in dims))


def mask_from_suffix(suffix: str) -> tuple[int, ...]:
    """Parse the ``5_6`` part of ``...-mask5_6`` into ``(5, 6)``."""
    try:
        return tuple(int(p) for p in suffix.split("_"))
    except ValueError:
        raise UserError(
            f"bad mask suffix {suffix!r}: expected 0-based indices joined by '_', e.g. '5_6'."
        ) from None


def mask_to_suffix(mask: Iterable[int]) -> str:
    """``(5, 6)`` -> ``'5_6'``."""
    return "_".join(str(int(d)) for d in mask)


@dataclass(frozen=True)
class Mask:
    """A validated mask with precomputed index arrays.

    Example:
        >>> m = Mask.create([2], obs_dim=11)
        >>> m.visible.tolist()[:3], m.hidden.tolist()
        ([0, 1, 3], [2])
        >>> m.split(np.arange(11.0))[1]
        array([2.])
    """

    dims: tuple[int, ...]
    obs_dim: int
    visible: np.ndarray
    hidden: np.ndarray

    @classmethod
    def create(cls, mask: Iterable[int], obs_dim: int) -> Mask:
        dims = validate_mask(mask, obs_dim)
        hidden = np.asarray(dims, dtype=np.intp)
        visible = np.setdiff1d(np.arange(obs_dim, dtype=np.intp), hidden)
        return cls(dims=dims, obs_dim=obs_dim, visible=visible, hidden=hidden)

    @property
    def visible_dim(self) -> int:
        return int(self.visible.size)

    def split(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return (visible, hidden) parts along the last axis of ``obs``."""
        if obs.shape[-1] != self.obs_dim:
            raise UserError(
                f"observation has {obs.shape[-1]} dims but this mask is for {self.obs_dim}-dim "
                "observations of the base task; check that the data and the env use the same task."
            )
        return np.take(obs, self.visible, axis=-1), np.take(obs, self.hidden, axis=-1)
