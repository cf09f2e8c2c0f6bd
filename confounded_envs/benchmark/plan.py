"""Turn (envs x methods x seeds) into the list of jobs, and check them before any training."""

from __future__ import annotations

import warnings
from collections.abc import Iterable
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium as gym

from confounded_envs.benchmark.config import RunConfig, check_arm
from confounded_envs.benchmark.envs import base_id_of, env_key, make_train_env
from confounded_envs.errors import UserError
from confounded_envs.ids import parse_confounded_id
from confounded_envs.registry import CheckpointNotFoundError, package_registry

__all__ = ["plan_jobs", "preflight", "check_env", "check_seq_len"]

_SHOWN_IDS = 8  # confounded IDs listed in an error message


def _confounded_ids(base_id: str | None = None) -> list[str]:
    """The registered confounded IDs (of one base task)."""
    return [
        k
        for k in gym.registry
        if (parsed := parse_confounded_id(k)) and base_id in (None, parsed[0])
    ]


def _some(ids: list[str]) -> str:
    more = f", ... ({len(ids)} in all)" if len(ids) > _SHOWN_IDS else ""
    return ", ".join(ids[:_SHOWN_IDS]) + more


def _is_task(env_id: str) -> bool:
    """Registered, or a task of the package registry (whose module registers it on use)."""
    return env_id in gym.registry or package_registry().task(env_id) is not None


def check_env(env_id: str, method: str) -> None:
    """Refuse an env ID that ``method`` cannot train on, before anything is built.

    Every method but ``full`` trains on a confounded (masked) ID; ``full`` takes a
    confounded ID or its base task. A base task given to another method would
    silently train the full-state task under that method's name.

    Raises:
        UserError: naming the confounded IDs to use.
    """
    parsed = parse_confounded_id(env_id)
    if method == "full":
        if _is_task(base_id_of(env_id)):
            return
    elif parsed is None and _is_task(env_id):
        ids = _confounded_ids(env_id) or _confounded_ids()
        raise UserError(
            f"{env_id!r} is not a confounded env ID: method {method!r} trains on a masked "
            f"task (only 'full' trains a base task). Use one of: {_some(ids)}"
        )
    elif env_id in gym.registry:
        return
    ids = _confounded_ids(parsed[0] if parsed else None) or _confounded_ids()
    raise UserError(f"unknown env {env_id!r}; registered confounded IDs: {_some(ids)}")


def check_seq_len(env_id: str, cfg: RunConfig) -> None:
    """Refuse a recurrent segment longer than an episode can be.

    Raises:
        UserError: naming the valid range, 1 to the env's episode limit.
    """
    spec = gym.spec(env_id)
    limit = cfg.max_episode_steps or spec.max_episode_steps
    if limit is not None and cfg.sac.seq_len > limit:
        raise UserError(
            f"--seq-len {cfg.sac.seq_len} is longer than an episode of {env_id} can be "
            f"({limit} steps); give 1 to {limit}"
        )


def _warn_no_training(cfg: RunConfig) -> None:
    if cfg.sac.learning_starts >= cfg.total_steps:
        warnings.warn(
            f"--learning-starts {cfg.sac.learning_starts} >= --steps {cfg.total_steps}: SAC "
            "takes only random warm-up steps and never trains; lower --learning-starts "
            "or raise --steps",
            UserWarning,
            stacklevel=3,
        )


# The settings that name a path: made absolute, as worker processes and Ray tasks need
# not share this process's working directory.
_PATHS = ("out", "checkpoint_dir", "registry", "tensorboard_log")


def plan_jobs(
    envs: Iterable[str],
    methods: Iterable[str],
    seeds: Iterable[int],
    template: RunConfig | None = None,
    **settings: Any,
) -> list[RunConfig]:
    """One :class:`RunConfig` per (env, method, seed): ``template`` with that env,
    method and seed (the template's own are placeholders; default: ``RunConfig``'s
    defaults).

    ``full`` trains on the base task, so masks of one task share their full runs:
    the duplicates are dropped. Paths are made absolute: worker processes and Ray
    tasks need not share this process's working directory. Warns when the SAC
    warm-up (``learning_starts``) covers the whole budget: such jobs never train.

    Example:
        ``plan_jobs(["ConfoundedHopper-v5-mask2"], ["none", "causal"], [0, 1],
        RunConfig("", "none", 0, total_steps=50_000, out="runs/quick"))``

    ``settings`` (deprecated, for one release): ``RunConfig`` fields as keywords, the
    old untyped form, applied over the template.

    Raises:
        UserError: an unknown method, or an env ID the method cannot train on.
    """
    base = template if template is not None else RunConfig(env_id="", method="none", seed=0)
    if settings:
        warnings.warn(
            "plan_jobs(envs, methods, seeds, **settings) is deprecated; pass the shared "
            "settings as a RunConfig: plan_jobs(envs, methods, seeds, "
            "RunConfig('', 'none', 0, **settings))",
            DeprecationWarning,
            stacklevel=2,
        )
        base = replace(base, **settings)
    absolute: dict[str, Any] = {
        k: str(Path(v).expanduser().resolve())
        for k in _PATHS
        if (v := getattr(base, k)) is not None
    }
    base = replace(base, **absolute)
    methods, seeds = [check_arm(m) for m in methods], list(seeds)
    jobs, seen = [], set()
    for env_id in envs:
        for method in methods:
            check_env(env_id, method)
            if method == "recurrent":
                check_seq_len(env_id, base)
            for seed in seeds:
                key = (env_key(env_id, method), method, seed)
                if key not in seen:
                    seen.add(key)
                    jobs.append(replace(base, env_id=env_id, method=method, seed=seed))
    _warn_no_training(base)
    return jobs


def preflight(jobs: Iterable[RunConfig]) -> None:
    """Build each distinct (env, method) once, so a missing potential fails now, not hours in.

    Raises:
        UserError: e.g. no checkpoint for a shaping method; the message names the
            ``potentials.fit`` command that makes it.
    """
    checked = set()
    for cfg in jobs:
        if (cfg.env_id, cfg.method) in checked:
            continue
        checked.add((cfg.env_id, cfg.method))
        try:
            make_train_env(cfg).close()
        except (CheckpointNotFoundError, gym.error.Error) as e:
            raise UserError(f"{cfg.env_id} / {cfg.method}: {e}") from e
