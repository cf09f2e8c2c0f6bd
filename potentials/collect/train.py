"""Training the SAC behaviour policy to the level budgets, resuming from the work dir."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym

from potentials.collect.progress import CsvLog, log, make_bar, make_progress_callback
from potentials.collect.workdir import SacRun, save_checkpoint

__all__ = ["Trained", "train_to_budgets"]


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
    # A fresh seed per resume point: the resumed run is reproducible, if not identical.
    model.set_random_seed(run.seed + model.num_timesteps)
    log(f"resuming {run.base_id} from {model.num_timesteps} steps ({run.work})")
    return model, model.num_timesteps


def train_to_budgets(
    run: SacRun, state: dict[str, Any], progress: bool, stop_after_steps: int | None
) -> Trained:
    """Train to the largest budget, checkpointing at every target (see ``SacRun.targets``).

    ``stop_after_steps`` stops, as a kill would, after the first checkpoint at or past it.
    """
    from confounded_envs.benchmark.split_lr_sac import without_log_folder

    model, resumed_from = _load_or_create(run, state)
    without_log_folder(model)
    csv_log = CsvLog(run.work / "train_log.csv", resume_at=model.num_timesteps)
    bar = make_bar(progress, model.num_timesteps, run.max_budget, f"SAC {run.base_id}")
    callback = make_progress_callback(bar, csv_log)
    stopped = False
    for target in run.targets:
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
