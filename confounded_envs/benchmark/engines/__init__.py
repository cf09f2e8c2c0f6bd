"""The engines that train the protocol's SAC, and the *units* the executors run.

- ``sb3``: SB3's SAC, one (env, method, seed) job a unit (``engines/sb3.py``);
- ``batched``: the seeds of one env stacked in one process (``engines/batched/``);
- ``recurrent``: recurrent SAC (method ``recurrent``), its seeds stacked in one process
  as the batched engine's (``engines/recurrent/``).

A unit is the list of jobs one process trains: one SB3 job, or the seeds (of one or more
arms of one env, with equal observation sizes and settings) that one batched (or
recurrent) process steps in lockstep. All engines write the same run folders, so
``summarize``, the plots and the executors read their runs alike. A seed's run does not
depend on which seeds share its unit.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from typing import Any

from confounded_envs.benchmark.config import RunConfig, order_methods
from confounded_envs.benchmark.runner import JobContext, JobResult, prepare_job, run_dir_of
from confounded_envs.benchmark.snapshots import find_snapshot, snapshot_step

__all__ = ["Unit", "make_units", "run_unit", "run_job", "MAX_SEEDS_PER_PROCESS"]

Unit = list[RunConfig]
MAX_SEEDS_PER_PROCESS = 10
# Arms that see the base task's observation (a larger one); every other arm, the
# controls 'constant' and 'causal-invariant' included, sees the masked one.
_FULL_SIZED = ("full",)


def _resume_step(cfg: RunConfig) -> int:
    return snapshot_step(find_snapshot(run_dir_of(cfg)))


def _group_key(cfg: RunConfig) -> str:
    """Jobs with equal keys may share a batched process: all settings but seed and arm."""
    d = cfg.to_dict()
    # gamma_pbrs too: the shaping lives in each seed's own env, and an invariant arm's
    # differs from the other arms' by definition (they still share one process).
    for k in ("seed", "method", "keep_buffers", "gamma_pbrs"):
        d.pop(k)
    d["obs"] = "full" if cfg.method in _FULL_SIZED else "masked"
    d["resume_at"] = _resume_step(cfg)  # lockstep: a process's seeds continue from one step
    return json.dumps(d, sort_keys=True)


def make_units(
    configs: Sequence[RunConfig], workers: int = 1, max_seeds: int = MAX_SEEDS_PER_PROCESS
) -> list[Unit]:
    """Group jobs into units: SB3 jobs alone; batched jobs by :func:`_group_key`, each
    group ordered by seed, then arm, and split evenly so that ``workers`` processes have
    work, at most ``max_seeds`` a unit."""
    units: list[Unit] = [[c] for c in configs if c.engine == "sb3"]
    groups: dict[str, list[RunConfig]] = {}
    for c in configs:
        if c.engine != "sb3":  # the engine is part of the key: one engine a process
            groups.setdefault(_group_key(c), []).append(c)
    per_group = max(1, math.ceil(workers / max(1, len(groups))))
    for group in groups.values():
        # Seed by seed across the arms (none 0, causal 0, none 1, ...), so that every
        # process trains a mix of arms and a campaign cut short holds matched seeds of
        # every arm, not all of one arm and none of another.
        rank = {m: i for i, m in enumerate(order_methods(c.method for c in group))}
        group.sort(key=lambda c: (c.seed, rank[c.method]))
        parts = min(len(group), max(per_group, math.ceil(len(group) / max_seeds)))
        size = math.ceil(len(group) / parts)
        units += [group[i : i + size] for i in range(0, len(group), size)]
    return units


def _close(jobs: Sequence[JobContext]) -> None:
    for j in jobs:
        j.close()


def run_unit(unit: Unit, progress: str = "none") -> list[JobResult]:
    """Train one unit; a finished run is skipped, a stopped one resumed."""
    cfg = unit[0]
    if cfg.engine == "sb3":
        from confounded_envs.benchmark.engines.sb3 import run_sb3_job

        assert len(unit) == 1, "an SB3 unit is one job"
        job = prepare_job(cfg)
        if isinstance(job, JobResult):
            return [job]
        try:
            return [job.finish(run_sb3_job(job, progress))]
        finally:
            job.close()
    if cfg.engine == "recurrent":
        from confounded_envs.benchmark.engines.recurrent.runner import (
            recurrent_settings,
            run_recurrent,
        )

        return _run_stack(unit, recurrent_settings(cfg.sac.device), run_recurrent, progress)
    from confounded_envs.benchmark.engines.batched.runner import engine_settings, run_batched

    return _run_stack(unit, engine_settings(cfg.precision, cfg.sac.device), run_batched, progress)


def _run_stack(
    unit: Unit, applied: dict[str, Any], train: Callable[..., int], progress: str
) -> list[JobResult]:
    """Prepare a stacked unit's jobs, train the unfinished ones with ``train``, finish them."""
    results: list[JobResult] = []
    jobs: list[JobContext] = []
    try:
        for c in unit:
            job = prepare_job(c, {**applied, "seeds_in_process": [u.seed for u in unit]})
            (results if isinstance(job, JobResult) else jobs).append(job)  # type: ignore[arg-type]
        if jobs:
            steps = train(jobs, applied, progress)
            results += [j.finish(steps) for j in jobs]
        return results
    finally:
        _close(jobs)


def run_job(cfg: RunConfig, progress: str = "none") -> JobResult:
    """Train, evaluate and log one job; resume it or skip it when it was run before.

    Args:
        cfg: the job.
        progress: ``"bar"`` (tqdm over steps), ``"log"`` (a line per evaluation) or ``"none"``.
    """
    return run_unit([cfg], progress)[0]
