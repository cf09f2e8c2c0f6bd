"""Normalisation of states, actions and rewards, shared by every method.

The statistics are stored in the checkpoint, so the env applies exactly the
transform the network was trained with.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from confounded_envs.checkpoints import RewardNormalisation

__all__ = ["Normaliser", "RewardScale", "OfflineArrays", "normalise", "scale_actions"]


@dataclass(frozen=True)
class Normaliser:
    """``(x - mean) / std`` with the data's statistics (std floored: constant dims stay finite)."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, x: np.ndarray, floor: float = 1e-3) -> Normaliser:
        x = np.asarray(x, dtype=np.float64)
        return cls(mean=x.mean(0), std=np.maximum(x.std(0), floor))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return ((x - self.mean) / self.std).astype(np.float32)


@dataclass(frozen=True)
class RewardScale:
    """Mean-normalised rewards, ``(y - mean) / std``, as the paper's offline training uses.

    Why: potentials of tasks whose rewards differ by orders of magnitude are
    then on comparable scales, and ``b`` (the largest normalised reward) and the
    value clip ``[min, max] / (1 - gamma)`` follow from the same numbers.
    """

    mean: float
    std: float

    @classmethod
    def fit(cls, y: np.ndarray) -> RewardScale:
        return cls(mean=float(np.mean(y)), std=float(max(np.std(y), 1e-8)))

    def __call__(self, y: np.ndarray) -> np.ndarray:
        return ((y - self.mean) / self.std).astype(np.float32)

    def as_dict(self) -> RewardNormalisation:
        return {"mean": self.mean, "std": self.std, "kind": "standardise"}


def scale_actions(x: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Map env actions in ``[low, high]`` to ``[-1, 1]`` (the tanh policies' range)."""
    return np.clip(2.0 * (x - low) / (high - low) - 1.0, -1.0, 1.0).astype(np.float32)


@dataclass
class OfflineArrays:
    """What every method trains on: normalised states ``(N, d)``, actions in ``[-1, 1]``,
    normalised rewards, flags, and the episode id of each row (rows of an
    episode are contiguous and in time order)."""

    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    s_next: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    episode: np.ndarray

    def fingerprint(self) -> str:
        """sha256 of the arrays: a run directory is only resumed on the same data."""
        import hashlib

        h = hashlib.sha256()
        for v in asdict(self).values():
            a = np.ascontiguousarray(v)
            h.update(str((a.dtype, a.shape)).encode())
            h.update(a.tobytes())
        return h.hexdigest()

    def tensors(self) -> dict:
        import torch

        out = {k: torch.as_tensor(np.asarray(v)) for k, v in asdict(self).items()}
        out["terminated"], out["truncated"] = out["terminated"].bool(), out["truncated"].bool()
        return out


def normalise(tr) -> tuple[OfflineArrays, Normaliser, RewardScale]:
    """Normalise :class:`potentials.transitions.Transitions` with their own statistics."""
    norm = Normaliser.fit(tr.obs)
    scale = RewardScale.fit(tr.rewards)
    arrays = OfflineArrays(
        s=norm(tr.obs),
        x=scale_actions(tr.actions, tr.action_low, tr.action_high),
        y=scale(tr.rewards),
        s_next=norm(tr.next_obs),
        terminated=tr.terminated.astype(bool),
        truncated=tr.truncated.astype(bool),
        episode=tr.episode.astype(np.int64),
    )
    return arrays, norm, scale
