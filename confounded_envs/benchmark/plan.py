"""Turn (envs x methods x seeds) into the list of jobs, and check them before any training."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import replace
from pathlib import Path
from typing import Any

from confounded_envs.benchmark.config import ARMS, SHAPING_METHODS, RunConfig
from confounded_envs.benchmark.envs import env_key, make_env

__all__ = ["plan_jobs", "preflight"]


def plan_jobs(
    envs: Iterable[str], methods: Iterable[str], seeds: Iterable[int], **settings: Any
) -> list[RunConfig]:
    """One :class:`RunConfig` per (env, method, seed), ``settings`` shared by all.

    ``full`` trains on the base task, so masks of one task share their full runs:
    the duplicates are dropped. Paths are made absolute: worker processes and Ray
    tasks need not share this process's working directory.
    """
    for name in ("out", "checkpoint_dir", "registry"):
        if settings.get(name) is not None:
            settings[name] = str(Path(settings[name]).resolve())
    template = RunConfig(env_id="", method="none", seed=0, **settings)
    jobs, seen = [], set()
    for env_id in envs:
        for method in methods:
            if method not in ARMS:
                raise ValueError(f"unknown method {method!r}; choose from {list(ARMS)}")
            for seed in seeds:
                key = (env_key(env_id, method), method, seed)
                if key not in seen:
                    seen.add(key)
                    jobs.append(replace(template, env_id=env_id, method=method, seed=seed))
    return jobs


def preflight(jobs: Iterable[RunConfig]) -> None:
    """Build each distinct (env, method) once, so a missing potential fails now, not hours in.

    Raises:
        ValueError: e.g. no checkpoint for a shaping method; the message names the
            ``potentials.fit`` command that makes it.
    """
    checked = set()
    for cfg in jobs:
        if (cfg.env_id, cfg.method) in checked:
            continue
        checked.add((cfg.env_id, cfg.method))
        kwargs = {}
        if cfg.method in SHAPING_METHODS:
            kwargs = dict(
                beta=cfg.beta,
                gamma_pbrs=cfg.gamma_pbrs,
                checkpoint_dir=cfg.checkpoint_dir,
                registry=cfg.registry,
            )
        make_env(cfg.env_id, cfg.method, frame_stack=cfg.frame_stack, **kwargs).close()
