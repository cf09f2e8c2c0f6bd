"""Tiny datasets in seconds from scripted random policies (tests, the README demo)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym

from confounded_envs.errors import UserError
from potentials.collect.levels import TINY_LEVELS, check_collectable
from potentials.collect.record import (
    action_box,
    random_policy_returns,
    record_episodes,
    scaled_random,
)
from potentials.collect.write import write_levels

__all__ = ["collect_tiny"]


def collect_tiny(
    base_id: str,
    levels: Sequence[str] = ("tiny",),
    steps_per_level: int | None = 3000,
    episodes_per_level: int | None = None,
    max_episode_steps: int = 100,
    seed: int = 0,
    ref_episodes: int = 20,
    overwrite: bool = False,
) -> list[str]:
    """Tiny datasets from scripted random policies, in seconds; returns the dataset IDs."""
    check_collectable(base_id)
    bad = [lv for lv in levels if lv not in TINY_LEVELS]
    if bad:
        raise UserError(f"unknown tiny levels {bad}; choose from {sorted(TINY_LEVELS)}.")
    if episodes_per_level is not None:
        steps_per_level = None
    env = gym.make(base_id, max_episode_steps=max_episode_steps)
    recorded, meta = {}, {}
    for i, lv in enumerate(levels):
        rec_seed = seed + 1_000_000 * (i + 1)
        recorded[lv] = _record_level(env, lv, rec_seed, steps_per_level, episodes_per_level)
        meta[lv] = {
            "budget": 0,
            "seed": seed,
            "record_seed": rec_seed,
            "behaviour_policy": f"uniform random actions scaled by {TINY_LEVELS[lv]}",
            "max_episode_steps": max_episode_steps,
        }
    ref = random_policy_returns(env, ref_episodes, seed + 999_000)
    return write_levels(
        base_id,
        env,
        recorded,
        meta,
        float(ref.mean()),
        ref_episodes,
        algorithm=lambda lv: f"scripted random policy (scales {TINY_LEVELS[lv]})",
        description=lambda lv: (
            f"Tiny {base_id} data for tests and demos: uniform random actions scaled by "
            f"{TINY_LEVELS[lv]} (cycled per episode), {max_episode_steps}-step episodes, "
            "full observations."
        ),
        overwrite=overwrite,
    )


def _record_level(
    env: gym.Env,
    level: str,
    rec_seed: int,
    steps_per_level: int | None,
    episodes_per_level: int | None,
) -> list[dict[str, Any]]:
    make = scaled_random(action_box(env), TINY_LEVELS[level], rec_seed)
    eps: list[dict[str, Any]] = []
    # One policy per episode, so "tiny" alternates its scales episode by episode.
    while (episodes_per_level is not None and len(eps) < episodes_per_level) or (
        steps_per_level is not None and sum(len(e["rewards"]) for e in eps) < steps_per_level
    ):
        eps += record_episodes(env, make(len(eps)), n_episodes=1, seed=rec_seed + len(eps))
    return eps
