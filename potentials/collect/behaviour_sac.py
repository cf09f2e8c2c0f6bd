"""``collect_sac``: validate, train to the budgets or target returns (resumable), record
the levels, write."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym

from confounded_envs.errors import UserError
from confounded_envs.resume import lock_work_dir
from potentials.collect.levels import (
    check_budgets,
    check_collectable,
    check_target_returns,
    default_budgets,
    recipe_version,
)
from potentials.collect.progress import log
from potentials.collect.record import returns
from potentials.collect.snapshots import record_levels, write_sac_levels
from potentials.collect.train import train_to_budgets, train_to_returns
from potentials.collect.workdir import (
    SacRun,
    default_out_dir,
    load_state,
    resolved_budgets,
    work_dir,
)

__all__ = ["collect_sac"]


DEFAULT_STEPS_PER_LEVEL = 100_000
"""steps a SAC level records by default (``--steps-per-level``), as a registry recipe's do"""


def _positive(**values: int | None) -> None:
    for name, v in values.items():
        if v is not None and v <= 0:
            raise UserError(f"{name} must be > 0, got {v}.")


def _sac_kwargs(max_budget: int, learning_starts: int | None) -> dict[str, Any]:
    """SB3 defaults, except a buffer no larger than the run (it never wraps)."""
    kwargs: dict[str, Any] = {"buffer_size": min(1_000_000, max_budget)}
    if learning_starts is not None:
        if learning_starts < 0:
            raise UserError(f"learning_starts must be >= 0, got {learning_starts}.")
        kwargs["learning_starts"] = learning_starts
    return kwargs


def _validate(
    base_id: str,
    levels: Sequence[str],
    budgets: Sequence[int] | None,
    steps: int,
    *,
    target_returns: Sequence[float] | None,
    dataset_version: int | None,
    steps_per_level: int | None,
    episodes_per_level: int | None,
    seed: int,
    out_dir: str | Path,
    checkpoint_every: int,
    learning_starts: int | None,
    max_episode_steps: int | None,
    ref_episodes: int,
) -> SacRun:
    """Every setting checked before anything is written; the run's :class:`SacRun`."""
    check_collectable(base_id)
    if not levels:
        raise UserError("no levels given.")
    _positive(
        steps=steps,
        steps_per_level=steps_per_level,
        episodes_per_level=episodes_per_level,
        checkpoint_every=checkpoint_every,
        ref_episodes=ref_episodes,
        max_episode_steps=max_episode_steps,
    )
    if target_returns is not None:
        if budgets:
            raise UserError("give --budgets or --target-returns, not both.")
        check_target_returns(levels, target_returns)
        budgets = []
    else:
        budgets = list(budgets) if budgets else default_budgets(levels, steps)
        check_budgets(levels, budgets)
    if dataset_version is None:
        # learning_starts too: another warm-up trains another behaviour policy
        made = (seed, steps_per_level, episodes_per_level, max_episode_steps, learning_starts)
        default = made == (0, DEFAULT_STEPS_PER_LEVEL, None, None, None)
        dataset_version = recipe_version(base_id, levels, target_returns, default)
    if dataset_version < 0:
        raise UserError(f"dataset_version must be >= 0, got {dataset_version}.")
    return SacRun(
        base_id=base_id,
        levels=list(levels),
        budgets=list(budgets),
        target_returns=None if target_returns is None else [float(t) for t in target_returns],
        max_steps=steps if target_returns is not None else None,
        dataset_version=dataset_version,
        # episodes_per_level, when given, wins: record exactly that many.
        steps_per_level=None if episodes_per_level is not None else steps_per_level,
        episodes_per_level=episodes_per_level,
        seed=seed,
        work=work_dir(out_dir, base_id, dataset_version),
        checkpoint_every=checkpoint_every,
        ref_episodes=ref_episodes,
        env_kwargs={"max_episode_steps": max_episode_steps} if max_episode_steps else {},
        sac_kwargs=_sac_kwargs(budgets[-1] if budgets else steps, learning_starts),
    )


def _level_summary(recorded: dict[str, list[dict]], run: SacRun) -> dict[str, dict]:
    targets: list[float | None] = [None] * len(run.levels)
    if run.target_returns is not None:
        targets = [*run.target_returns]
    return {
        lv: {
            "budget": b,
            "target_return": target,
            "episodes": len(recorded[lv]),
            "steps": int(sum(len(e["rewards"]) for e in recorded[lv])),
            "mean_return": float(returns(recorded[lv]).mean()),
        }
        for lv, b, target in zip(run.levels, run.budgets, targets, strict=True)
    }


def collect_sac(
    base_id: str,
    levels: Sequence[str] = ("simple", "medium", "expert"),
    budgets: Sequence[int] | None = None,
    steps: int = 120_000,
    target_returns: Sequence[float] | None = None,
    dataset_version: int | None = None,
    steps_per_level: int | None = DEFAULT_STEPS_PER_LEVEL,
    episodes_per_level: int | None = None,
    seed: int = 0,
    out_dir: str | Path | None = None,
    checkpoint_every: int = 10_000,
    threads: int = 1,
    learning_starts: int | None = None,
    max_episode_steps: int | None = None,
    ref_episodes: int = 100,
    overwrite: bool = False,
    stop_after_steps: int | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Train the full-state SAC behaviour policy, record the levels, write the datasets.

    Each level is the SAC snapshot at its budget (``budgets``, default: fractions of
    ``steps``) or, with ``target_returns``, at the first episode end where the recent
    mean training return reaches the level's target (``steps`` then caps training).
    ``dataset_version``: the written IDs' ``-v<N>`` (default: the registry recipe's
    version when these are its levels at its targets, else 0; see
    :func:`~potentials.collect.levels.recipe_version`). ``python -m potentials.collect
    --task T`` follows the recipe (:func:`potentials.collect.cli.recipe_settings`).
    The work dir is ``<out_dir>/<task>`` for version 0, ``<out_dir>/<task>-v<N>``
    otherwise, so each version's training resumes in its own.
    Resumable: rerun with the same arguments after a kill (``out_dir`` default:
    :func:`~potentials.collect.workdir.default_out_dir`). ``stop_after_steps`` stops
    (as a kill would) after the first checkpoint at or past that many steps (tests).
    Returns a summary: ``resumed_from``, ``timesteps``, ``datasets``, ``work_dir``, ``levels``.

    Raises:
        UserError: a setting out of range, or a work dir made with other settings.
        TargetNotReached: a target return unmet after ``steps`` (a rerun with a
            larger ``steps`` continues).
    """
    from potentials.training import torch_threads

    _positive(threads=threads)
    run = _validate(
        base_id,
        levels,
        budgets,
        steps,
        target_returns=target_returns,
        dataset_version=dataset_version,
        out_dir=default_out_dir() if out_dir is None else out_dir,
        steps_per_level=steps_per_level,
        episodes_per_level=episodes_per_level,
        seed=seed,
        checkpoint_every=checkpoint_every,
        learning_starts=learning_starts,
        max_episode_steps=max_episode_steps,
        ref_episodes=ref_episodes,
    )
    with torch_threads(threads):
        return _collect(run, base_id, overwrite, stop_after_steps, progress)


def _collect(
    run: SacRun, base_id: str, overwrite: bool, stop_after_steps: int | None, progress: bool
) -> dict[str, Any]:
    lock = lock_work_dir(run.work, "used")  # by another collect of the same task
    try:
        return _collect_locked(run, base_id, overwrite, stop_after_steps, progress)
    finally:
        os.close(lock)


def _collect_locked(
    run: SacRun, base_id: str, overwrite: bool, stop_after_steps: int | None, progress: bool
) -> dict[str, Any]:
    state = load_state(run)
    train = train_to_budgets if run.target_returns is None else train_to_returns
    trained = train(run, state, progress, stop_after_steps)
    summary: dict[str, Any] = {
        "resumed_from": trained.resumed_from,
        "timesteps": trained.timesteps,
        "work_dir": run.work,
        "datasets": [],
        "levels": {},
    }
    if trained.stopped:
        log(f"stopped after {trained.timesteps} steps (--stop-after-steps); rerun to resume")
        return summary
    run = resolved_budgets(run, state)
    env = gym.make(base_id, **run.env_kwargs)
    recorded, meta = record_levels(run, env, state)
    summary["levels"] = _level_summary(recorded, run)
    summary["datasets"] = write_sac_levels(run, env, recorded, meta, overwrite)
    return summary
