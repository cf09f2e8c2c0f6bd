"""Checkpoint writing: a fit's tensors plus the metadata that makes it reproducible.

The format is ``confounded_envs.checkpoints`` (safetensors + JSON); this adds
what only the fitting side knows: the normalisation, datasets, config, losses.
"""

from __future__ import annotations

import platform
from dataclasses import asdict
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import confounded_envs
from confounded_envs.checkpoints import CheckpointMetadata, checkpoint_paths, save_checkpoint
from confounded_envs.provenance import library_versions
from potentials.diskfull import disk_full_is_user_error
from potentials.normalisation import Normaliser, RewardScale
from potentials.training import FitOutput

__all__ = ["checkpoint_stem", "write_checkpoint"]


def checkpoint_stem(out_dir: str | Path, env_id: str, method: str) -> Path:
    """``<out>/<env_id>/<method>``: the layout ``gym.make(..., checkpoint_dir=out)`` reads."""
    return Path(out_dir) / env_id / method


def _final(history: dict[str, list[dict[str, float]]]) -> dict[str, Any]:
    return {phase: rows[-1] for phase, rows in history.items() if rows}


def write_checkpoint(
    out_dir: str | Path,
    *,
    method: str,
    tr,
    fit: FitOutput,
    norm: Normaliser,
    scale: RewardScale,
    config: Any,
    gamma: float,
    metrics: dict[str, Any] | None = None,
    phi_mean: float | None = None,
    phi_mean_data: str | None = None,
) -> Path:
    """Write the checkpoint of ``fit`` for ``tr`` (the :class:`Transitions` it was fit on).

    ``phi_mean``/``phi_mean_data``: the potential's mean and the data it is taken on
    (causal fits; see :func:`potentials.phi_mean.phi_mean_of`).
    """
    meta = CheckpointMetadata(
        method=method,
        env_id=tr.env_id,
        base_id=tr.base_id,
        mask=list(tr.mask),
        obs_dim=int(tr.obs.shape[1]),
        base_obs_dim=int(tr.obs.shape[1] + tr.hidden_obs.shape[1]),
        network=fit.network,
        obs_mean=norm.mean.tolist(),
        obs_std=norm.std.tolist(),
        reward_normalisation=scale.as_dict(),
        gamma=gamma,
        datasets=list(tr.dataset_ids),
        hyperparameters=asdict(config),
        metrics={
            "final": _final(fit.history),
            "n_transitions": len(tr),
            **fit.records,
            **(metrics or {}),
        },
        package_version=confounded_envs.__version__,
        created=datetime.now(timezone.utc).isoformat(timespec="seconds")
        + f" on {platform.node() or 'unknown'}",
        phi_mean=phi_mean,
        phi_mean_data=phi_mean_data,
        versions=library_versions(),
    )
    stem = checkpoint_stem(out_dir, tr.env_id, method)
    # A half-written pair would only fail its sha256 check later: delete it, say why.
    with disk_full_is_user_error(stem.with_suffix(".safetensors"), cleanup=checkpoint_paths(stem)):
        weights, _ = save_checkpoint(stem, fit.tensors, meta)
    return weights
