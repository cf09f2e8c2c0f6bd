"""Recording each level with its SAC snapshot (cached), and writing the datasets."""

from __future__ import annotations

import json
import time
from typing import Any

import gymnasium as gym

from potentials.atomic import atomic_json
from potentials.collect.cache import load_episodes, save_episodes
from potentials.collect.progress import log
from potentials.collect.record import random_policy_returns, record_episodes, returns
from potentials.collect.workdir import SacRun
from potentials.collect.write import write_levels

__all__ = ["record_levels", "write_sac_levels"]


def _record_seed(run: SacRun, i: int) -> int:
    return run.seed + 1_000_000 * (i + 1)


def _record_with_snapshot(run: SacRun, env: gym.Env, snapshot: str, rec_seed: int) -> list[dict]:
    """Episodes of the snapshot's stochastic policy, torch's global RNG left as it was."""
    import torch
    from stable_baselines3 import SAC

    snap = SAC.load(run.work / snapshot, device="cpu")
    rng_state = torch.get_rng_state()
    torch.manual_seed(rec_seed)  # SB3 samples actions from torch's global generator
    try:
        return record_episodes(
            env,
            lambda o: snap.predict(o, deterministic=False)[0],
            n_steps=run.steps_per_level,
            n_episodes=run.episodes_per_level,
            seed=rec_seed,
        )
    finally:
        torch.set_rng_state(rng_state)


def _level(run: SacRun, env: gym.Env, state: dict, i: int) -> list[dict]:
    """Level ``i``'s episodes: from the cache if recorded with these settings, else recorded."""
    lv, b, rec_seed = run.levels[i], run.budgets[i], _record_seed(run, i)
    want = {
        "steps": run.steps_per_level or 0,
        "episodes": run.episodes_per_level or 0,
        "record_seed": rec_seed,
        "budget": b,
    }
    cache = run.work / f"episodes_{lv}_{b}.npz"
    eps = load_episodes(cache, want)
    if eps is None:
        t0 = time.time()
        eps = _record_with_snapshot(run, env, state["snapshots"][str(b)], rec_seed)
        save_episodes(cache, eps, want)
        n, rets = sum(len(e["rewards"]) for e in eps), returns(eps)
        log(
            f"recorded {lv} ({b} steps' policy): {len(eps)} episodes, {n} steps, return "
            f"{rets.mean():.1f} +- {rets.std():.1f} ({n / (time.time() - t0):.0f} steps/s)"
        )
    return eps


def _level_meta(run: SacRun, state: dict, i: int) -> dict[str, Any]:
    b, lv = run.budgets[i], run.levels[i]
    reached = state["reached"].get(lv) if run.target_returns is not None else None
    return {
        "budget": b,
        # How the budget was chosen: given, or the step the level's target was reached.
        "target_return": reached["target"] if reached else "none (fixed budget)",
        "recent_mean_at_snapshot": reached["recent_mean"] if reached else "not recorded",
        "seed": run.seed,
        # Where training resumed before this level's snapshot, each point reseeded as
        # seed + step: what reproducing the snapshot needs besides the seed.
        "resumed_at": ", ".join(str(p) for p in state.get("resumed_at", []) if p < b) or "none",
        "record_seed": _record_seed(run, i),
        "behaviour_policy": "SB3 SAC, full observation, stochastic actions",
        "actions": "stochastic (predict(deterministic=False))",
        "sac_hyperparameters": "stable-baselines3 defaults; " + json.dumps(run.sac_kwargs),
        "snapshot": str(run.work / state["snapshots"][str(b)]),
    }


def record_levels(run: SacRun, env: gym.Env, state: dict) -> tuple[dict, dict]:
    """(episodes per level, metadata per level) for every level of ``run``."""
    recorded, meta = {}, {}
    for i, lv in enumerate(run.levels):
        recorded[lv] = _level(run, env, state, i)
        meta[lv] = _level_meta(run, state, i)
    return recorded, meta


def _ref_min(run: SacRun, env: gym.Env) -> float:
    """The random policy's mean return, cached: it costs ``ref_episodes`` episodes."""
    path = run.work / f"ref_min_{run.ref_episodes}.json"
    if path.is_file():
        return json.loads(path.read_text())["ref_min_score"]
    ref_min = float(random_policy_returns(env, run.ref_episodes, run.seed + 999_000).mean())
    atomic_json(path, {"ref_min_score": ref_min, "episodes": run.ref_episodes})
    return ref_min


def write_sac_levels(
    run: SacRun, env: gym.Env, recorded: dict, meta: dict, overwrite: bool
) -> list[str]:
    """Write the recorded levels as datasets; returns their IDs."""
    ref_min = _ref_min(run, env)
    _say_how_far_from_targets(run, recorded, ref_min)
    return write_levels(
        run.base_id,
        env,
        recorded,
        meta,
        ref_min,
        run.ref_episodes,
        algorithm=lambda lv: (
            f"SB3 SAC (defaults), full-state behaviour policy, snapshot at "
            f"{meta[lv]['budget']} steps, stochastic actions"
        ),
        description=lambda lv: (
            f"{run.base_id} '{lv}' level: SAC trained on the full observation for "
            f"{meta[lv]['budget']} steps (seed {run.seed}), episodes recorded with the "
            "policy's stochastic actions. Observations are the full base-task observation; "
            "apply a confounded env's mask with potentials.transitions.load_transitions."
        ),
        overwrite=overwrite,
        version=run.dataset_version,
    )


def _say_how_far_from_targets(run: SacRun, recorded: dict, ref_min: float) -> None:
    """Log each level's recorded mean return beside its target, and a note where it lies
    more than a quarter of the random-to-expert span away. Why: the target is judged on
    the trailing mean of training returns, which lags a steep learning curve (HalfCheetah)
    and is noisy on a flat one (Hopper), so the recorded level may sit either side."""
    if run.target_returns is None:
        return
    span = max(run.target_returns) - ref_min
    for lv, target in zip(run.levels, run.target_returns, strict=True):
        mean = float(returns(recorded[lv]).mean())
        far = abs(mean - target) > 0.25 * abs(span)
        note = " (note: more than a quarter of the random-to-expert span away)" if far else ""
        log(f"{run.base_id}: level {lv} recorded mean return {mean:.1f}, target {target:g}{note}")
