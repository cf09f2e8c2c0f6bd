"""Writing recorded levels as Minari datasets, with reference scores and provenance."""

from __future__ import annotations

import shlex
import sys
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from confounded_envs.errors import UserError
from potentials.collect.progress import log
from potentials.collect.record import returns
from potentials.minari_io import dataset_id, datasets_root, is_local, write_dataset

__all__ = ["AUTHOR", "command", "write_levels"]

AUTHOR = "confounded-envs (potentials.collect)"


def command() -> str:
    """The command line that made a dataset, stored in its metadata."""
    return "python -m potentials.collect " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def _metadata(level: str, rets: np.ndarray, best: str, ref_episodes: int) -> dict[str, Any]:
    """What every level's dataset records besides Minari's own fields."""
    return {
        "level": level,
        "ref_episodes": ref_episodes,
        "ref_max_score_from": f"best level's mean return ({best})",
        "ref_min_score_from": f"uniform random policy, mean over {ref_episodes} episodes",
        "mean_return": float(rets.mean()),
        "std_return": float(rets.std()),
        "full_observation": True,
        "command": command(),
    }


# What says how a level was made: a dataset already there with other values came from
# another run (a smoke test, an earlier recipe), and keeping it would be silently wrong.
SAME_MAKING = ("budget", "target_return", "seed", "record_seed")


def _check_kept(ds_id: str, meta: dict[str, Any]) -> None:
    """Refuse to keep ``ds_id`` when its metadata disagree with this run's on
    :data:`SAME_MAKING` (a key either lacks is not compared)."""
    import minari

    stored = minari.load_dataset(ds_id).storage.metadata
    differ = [
        f"{k} {stored[k]!r} there, {meta[k]!r} here"
        for k in SAME_MAKING
        if k in stored and k in meta and str(stored[k]) != str(meta[k])
    ]
    if differ:
        raise UserError(
            f"{ds_id} already exists in {datasets_root()} but was made another way "
            f"({'; '.join(differ)}); rerun with --overwrite to replace it, or move it away"
        )


def write_levels(
    base_id: str,
    env: gym.Env,
    recorded: dict[str, list[dict]],
    level_meta: dict[str, dict[str, Any]],
    ref_min: float,
    ref_episodes: int,
    algorithm: Callable[[str], str],
    description: Callable[[str], str],
    overwrite: bool,
    version: int | None = None,
) -> list[str]:
    """Write one dataset per level; ``ref_max_score`` is the best level's mean return.

    ``version``: the IDs' ``-v<N>`` (default: the task's current one, see
    :func:`potentials.minari_io.dataset_id`).
    """
    means = {lv: float(returns(eps).mean()) for lv, eps in recorded.items()}
    best = max(means, key=means.__getitem__)
    written = []
    for lv, eps in recorded.items():
        ds_id = dataset_id(base_id, lv, version)
        written.append(ds_id)
        if is_local(ds_id) and not overwrite:
            _check_kept(ds_id, level_meta[lv])
            log(f"{ds_id} already exists and was made the same way: kept (--overwrite replaces it)")
            continue
        rets = returns(eps)
        write_dataset(
            ds_id,
            eps,
            env,
            algorithm_name=algorithm(lv),
            description=description(lv),
            author=AUTHOR,
            ref_min_score=ref_min,
            ref_max_score=means[best],
            metadata={**_metadata(lv, rets, best, ref_episodes), **level_meta[lv]},
            overwrite=overwrite,
        )
        log(
            f"wrote {ds_id}: {len(eps)} episodes, {sum(len(e['rewards']) for e in eps)} steps, "
            f"return {rets.mean():.1f} +- {rets.std():.1f} -> {datasets_root()}"
        )
    return written
