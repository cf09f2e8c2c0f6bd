"""Training the SAC behaviour policy to the level budgets or target returns, resuming
from the work dir."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from confounded_envs.errors import UserError
from potentials.atomic import atomic_json
from potentials.collect.progress import CsvLog, log, make_bar, make_progress_callback
from potentials.collect.workdir import RECENT_EPISODES, SacRun, save_checkpoint, save_snapshot

__all__ = ["TargetNotReached", "Trained", "grow_buffer", "train_to_budgets", "train_to_returns"]

# The arrays of an SB3 ReplayBuffer, one row per stored transition.
_BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


class TargetNotReached(UserError):
    """A level's target return was not reached within the step cap."""


@dataclass
class Trained:
    resumed_from: int
    timesteps: int
    stopped: bool


def _load_or_create(run: SacRun, state: dict[str, Any]) -> tuple[Any, int]:
    """The latest checkpoint's model and buffer, or a fresh seeded SAC; and its steps."""
    from stable_baselines3 import SAC
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.utils import set_random_seed

    env = Monitor(gym.make(run.base_id, **run.env_kwargs))
    if state["latest"] is None:
        set_random_seed(run.seed)
        model = SAC("MlpPolicy", env, seed=run.seed, device="cpu", verbose=0, **run.sac_kwargs)
        log(
            f"training SAC on {run.base_id} (full state, SB3 defaults, {run.sac_kwargs}) to "
            f"{run.max_budget} steps; work dir {run.work}"
        )
        return model, 0
    latest = state["latest"]
    model = SAC.load(run.work / latest["model"], env=env, device="cpu")
    model.load_replay_buffer(run.work / latest["buffer"])
    grow_buffer(model, run.sac_kwargs["buffer_size"])
    # A fresh seed per resume point: the resumed run is reproducible, if not identical,
    # given where it resumed; the points go into the datasets' metadata (state.json
    # keeps them from the next checkpoint on, and a kill before it resumes here again).
    model.set_random_seed(run.seed + model.num_timesteps)
    points = state.setdefault("resumed_at", [])
    if model.num_timesteps not in points:
        points.append(model.num_timesteps)
    log(f"resuming {run.base_id} from {model.num_timesteps} steps ({run.work})")
    return model, model.num_timesteps


def train_to_budgets(
    run: SacRun, state: dict[str, Any], progress: bool, stop_after_steps: int | None
) -> Trained:
    """Train to the largest budget, checkpointing at each of ``SacRun.checkpoint_steps``.

    ``stop_after_steps`` stops, as a kill would, after the first checkpoint at or past it.
    """
    model, resumed_from, csv_log, bar = _start(run, state, progress)
    callback = make_progress_callback(bar, csv_log)
    stopped = False
    for target in run.checkpoint_steps:
        if model.num_timesteps >= target:
            continue
        model.learn(
            target - model.num_timesteps,
            reset_num_timesteps=False,
            callback=callback,
            log_interval=None,
        )
        save_checkpoint(model, run, state, target if target in run.budgets else None)
        t = model.num_timesteps
        log(f"{run.base_id}: checkpoint at {t} steps, recent mean return {csv_log.mean:.1f}")
        if stop_after_steps is not None and stop_after_steps <= t < run.max_budget:
            stopped = True
            break
    if bar is not None:
        bar.close()
    return Trained(resumed_from, model.num_timesteps, stopped)


def _start(run: SacRun, state: dict[str, Any], progress: bool) -> tuple[Any, int, CsvLog, Any]:
    """The model (fresh or resumed), the step it resumed from, its CSV log and tqdm bar."""
    from confounded_envs.benchmark.split_lr_sac import without_log_folder

    model, resumed_from = _load_or_create(run, state)
    without_log_folder(model)
    csv_log = CsvLog(
        run.work / "train_log.csv", resume_at=model.num_timesteps, window=RECENT_EPISODES
    )
    bar = make_bar(progress, model.num_timesteps, run.max_budget, f"SAC {run.base_id}")
    return model, resumed_from, csv_log, bar


def grow_buffer(model: Any, size: int) -> None:
    """Give ``model`` a replay buffer of ``size`` rows holding what its buffer holds.

    A buffer that never wrapped (no more transitions stored than rows) holds its
    transitions in order at rows ``0..n-1``; copied into a larger buffer they sample
    exactly as they would have in a buffer of that size from the start, so raising a
    run's cap on a resume changes nothing before the old cap. Fewer rows than stored, a
    buffer that already overwrote its oldest rows, and SB3's ``optimize_memory_usage``
    layout (the next observations live in the following rows) are refused.
    """
    buf = model.replay_buffer
    if buf.buffer_size == size:
        return
    if getattr(buf, "optimize_memory_usage", False):
        raise UserError("cannot resize a replay buffer with optimize_memory_usage=True.")
    n = buf.buffer_size if buf.full else buf.pos
    if size < n or (buf.full and model.num_timesteps > buf.buffer_size):
        raise UserError(
            f"cannot resize the saved replay buffer ({buf.buffer_size} rows, {n} stored, "
            f"{model.num_timesteps} steps trained) to {size} rows; use another --out-dir."
        )
    for name in _BUFFER_ARRAYS:
        old = getattr(buf, name, None)
        if old is None:  # a field this SB3 version does not have
            continue
        new = np.zeros((size, *old.shape[1:]), dtype=old.dtype)
        new[:n] = old[:n]
        setattr(buf, name, new)
    buf.buffer_size, buf.pos, buf.full = size, n % size, n == size
    model.buffer_size = size


def train_to_returns(
    run: SacRun, state: dict[str, Any], progress: bool, stop_after_steps: int | None
) -> Trained:
    """Train until every level's target return is reached, at most ``run.max_steps``.

    Checkpoints every ``checkpoint_every`` steps. A level's snapshot is saved, and
    ``state["reached"]`` records its step, at the episode end where the recent mean
    return (of the last :data:`RECENT_EPISODES` episodes, as ``train_log.csv`` logs it;
    none is judged before there are that many) first reaches its target; training goes
    on undisturbed, and stops at the last level's. Two targets reached at once share a
    snapshot. ``stop_after_steps`` stops, as a kill would, after the first checkpoint at
    or past it.

    Raises:
        TargetNotReached: ``max_steps`` trained and a target still unmet; the
            checkpoint is kept, so a rerun with a larger cap continues from it.
    """
    assert run.target_returns is not None
    _forget_after_checkpoint(state, run.work)
    model, resumed_from, csv_log, bar = _start(run, state, progress)
    levels = zip(run.levels, run.target_returns, strict=True)
    pending = [(lv, r) for lv, r in levels if lv not in state["reached"]]

    def at_episode_end(m: Any) -> bool:  # snapshot what is met; go on while any is not
        # NaN (fewer than RECENT_EPISODES episodes yet) meets nothing
        while pending and csv_log.full_mean >= pending[0][1]:
            _snapshot_level(m, run, state, pending.pop(0), csv_log.full_mean)
        return bool(pending)

    callback = make_progress_callback(bar, csv_log, at_episode_end)
    stopped = not at_episode_end(model)  # met at the checkpoint resumed from
    while pending and model.num_timesteps < run.max_budget and not stopped:
        t = model.num_timesteps
        end = min(run.max_budget, (t // run.checkpoint_every + 1) * run.checkpoint_every)
        model.learn(end - t, reset_num_timesteps=False, callback=callback, log_interval=None)
        save_checkpoint(model, run, state, None)
        t = model.num_timesteps
        log(f"{run.base_id}: checkpoint at {t} steps, recent mean return {csv_log.mean:.1f}")
        stopped = bool(pending) and stop_after_steps is not None and stop_after_steps <= t
    if bar is not None:
        bar.close()
    if pending and not stopped:
        lv, target = pending[0]
        raise TargetNotReached(
            f"{run.base_id}: level {lv!r} did not reach its target return {target:g} in "
            f"{run.max_budget} steps (recent mean {csv_log.mean:.1f}); the checkpoint in "
            f"{run.work} is kept: rerun with a larger --steps to continue from it."
        )
    return Trained(resumed_from, model.num_timesteps, stopped and bool(pending))


def _forget_after_checkpoint(state: dict[str, Any], work: Path) -> None:
    """Drop the levels reached after the checkpoint a resume starts from, and their
    snapshot files in ``work``.

    Why: the resumed run is reseeded there and takes another path; a level reached on
    the killed path past that step would mix the two (and ``train_log.csv``, cut at the
    checkpoint, no longer shows its crossing). It is reached again on the new path.
    """
    t = state["timesteps"]
    for lv, r in list(state["reached"].items()):
        if r["timesteps"] > t:
            del state["reached"][lv]
    for step in [k for k in state["snapshots"] if int(k) > t]:
        (work / state["snapshots"].pop(step)).unlink(missing_ok=True)


def _snapshot_level(
    model: Any, run: SacRun, state: dict[str, Any], level: tuple[str, float], mean: float
) -> None:
    """Save the policy that just reached ``level``'s target, and say so in ``state.json``.

    ``state["latest"]`` still names the last checkpoint: a kill before the next one
    resumes from there and reaches the level again (:func:`_forget_after_checkpoint`).
    """
    lv, target = level
    t = model.num_timesteps
    if str(t) not in state["snapshots"]:
        save_snapshot(model, run, state, t)
    state["reached"][lv] = {"target": target, "timesteps": t, "recent_mean": mean}
    atomic_json(run.work / "state.json", state)
    log(f"{run.base_id}: level {lv} reached its target return {target:g} at {t} steps")
