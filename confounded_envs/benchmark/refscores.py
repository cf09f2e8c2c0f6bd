"""Normalised scores: by the baseline's mean score of each env, and D4RL-style by
reference scores (from a JSON file or a local Minari dataset).

The D4RL score is ``100 * (R - ref_min) / (ref_max - ref_min)``; an env's reference
scores are looked up by its ID first, then by its base task.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from confounded_envs.benchmark.config import BASELINE
from confounded_envs.benchmark.envs import base_id_of
from confounded_envs.errors import UserError

__all__ = [
    "REGISTRY_SOURCE",
    "normalise",
    "load_ref_scores",
    "ref_scores_from_minari",
    "registry_ref_scores",
    "missing_refs",
]

REGISTRY_SOURCE = (
    "registry.yaml's reference scores: a uniform random policy (0) and full-state SAC "
    "at the evidence plan's budget (100)"
)


def normalise(
    stats: pd.DataFrame,
    baseline: str = BASELINE,
    ref_scores: dict[str, tuple[float, float]] | None = None,
) -> pd.DataFrame:
    """Add ``norm_best``/``norm_final`` (score / mean baseline score of the env) and, with
    reference scores, ``d4rl_best``/``d4rl_final``."""
    stats = stats.copy()
    base = stats[stats["method"] == baseline].groupby("env")[["best", "final"]].mean()
    for col in ("best", "final"):
        denom = stats["env"].map(base[col]) if not base.empty else np.nan
        stats[f"norm_{col}"] = stats[col] / denom
    bad = base[(base <= 0).any(axis=1)].index.tolist()
    if bad:
        warnings.warn(
            f"baseline {baseline!r} has a mean score <= 0 on {bad}: ratios to it "
            "are not meaningful there",
            stacklevel=2,
        )
    missing = sorted(set(stats["env"]) - set(base.index))
    if missing:
        warnings.warn(
            f"no {baseline!r} runs for {missing}: no normalised score there", stacklevel=2
        )
    if ref_scores:
        lo_hi = stats["env"].map(lambda e: _ref_for(e, ref_scores))
        lo = lo_hi.map(lambda r: r[0] if r else np.nan)
        hi = lo_hi.map(lambda r: r[1] if r else np.nan)
        for col in ("best", "final"):
            stats[f"d4rl_{col}"] = 100.0 * (stats[col] - lo) / (hi - lo)
    return stats


def _ref_for(env: str, refs: dict[str, tuple[float, float]]) -> tuple[float, float] | None:
    """Reference scores of an env: its own ID first, then its base task."""
    return refs.get(env) or refs.get(base_id_of(env))


def registry_ref_scores(
    registry: Any = None,
) -> tuple[dict[str, tuple[float, float]], dict[str, str]]:
    """``(random, sac)`` of each registry task that has both, and why each other has none."""
    from confounded_envs.registry import package_registry

    refs, missing = {}, {}
    for base, task in (registry or package_registry()).tasks.items():
        r = task.ref_scores
        if "random" in r and "sac" in r:
            refs[base] = (r["random"].score, r["sac"].score)
        else:
            lacks = [p for p in ("random", "sac") if p not in r]
            noun = "reference scores" if len(lacks) > 1 else "reference score"
            missing[base] = f"registry.yaml has no {' and '.join(lacks)} {noun} for {base}"
    return refs, missing


def missing_refs(envs: Any, refs: dict[str, tuple[float, float]], why: dict[str, str],
                 source: str) -> dict[str, str]:  # fmt: skip
    """Why each of ``envs`` gets no D4RL score (raw returns only there)."""
    out = {}
    for env in sorted(set(envs)):
        if _ref_for(env, refs) is None:
            out[env] = why.get(base_id_of(env)) or why.get(env) or f"{env} is not in {source}"
    return out


def load_ref_scores(path: str | Path) -> dict[str, tuple[float, float]]:
    """``{"Hopper-v5": {"min": -20, "max": 3234}, ...}`` (keys: env IDs or base tasks;
    ``ref_min_score``/``ref_max_score`` are accepted as the Minari spelling).

    Raises:
        UserError: the file is missing, is not JSON of that shape, or a min equals its max.
    """
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise UserError(f"--ref-scores {path}: no such file") from None
    except json.JSONDecodeError as e:
        raise UserError(f"--ref-scores {path}: not valid JSON ({e})") from None
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise UserError(f'{path}: give {{"<env ID or base task>": {{"min": ..., "max": ...}}}}')
    return {k: _min_max(v, f"{path}[{k!r}]") for k, v in data.items()}


def _min_max(v: dict[str, Any], where: str) -> tuple[float, float]:
    lo, hi = v.get("min", v.get("ref_min_score")), v.get("max", v.get("ref_max_score"))
    if lo is None or hi is None:
        raise UserError(f"{where} needs 'min' and 'max' (or ref_min_score/ref_max_score)")
    try:
        lo, hi = float(lo), float(hi)
    except (TypeError, ValueError):
        raise UserError(f"{where}: min and max must be numbers, got {lo!r}, {hi!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise UserError(f"{where}: min and max must be finite, got {lo}, {hi}")
    if hi == lo:
        raise UserError(f"{where}: min and max are equal")
    return lo, hi


def ref_scores_from_minari(spec: str) -> dict[str, tuple[float, float]]:
    """``"[KEY=]DATASET_ID"``: the ref scores of a local Minari dataset, keyed by KEY or by
    the ID of the env the dataset was recorded on.

    Raises:
        ImportError: minari is not installed (use ``--ref-scores FILE.json`` instead).
        UserError: no local dataset of that ID.
    """
    key, _, dataset_id = spec.rpartition("=")
    try:
        import minari
    except ImportError as e:
        raise ImportError(
            "--ref-minari needs minari: pip install 'minari[hdf5]', or give the "
            "scores as --ref-scores FILE.json"
        ) from e
    try:
        ds = minari.load_dataset(dataset_id)
    except FileNotFoundError:
        raise UserError(
            f"--ref-minari {spec}: no local Minari dataset {dataset_id!r} (looked in "
            "$MINARI_DATASETS_PATH, default ~/.minari/datasets); make or download it with "
            "python -m potentials.collect, or give the scores as --ref-scores FILE.json"
        ) from None
    meta = ds.storage.metadata
    if not key:
        recorded_on = getattr(getattr(ds, "env_spec", None), "id", None)
        if not recorded_on:
            raise UserError(f"dataset {dataset_id} names no env; pass KEY={dataset_id}")
        key = str(recorded_on)
    return {key: _min_max(meta, f"Minari dataset {dataset_id}")}
