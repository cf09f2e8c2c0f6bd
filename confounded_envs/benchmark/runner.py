"""Run one (env, method, seed) job of the protocol: train SAC, evaluate, snapshot, resume.

A job evaluates every ``eval_every`` steps and snapshots model + replay buffer
every ``snapshot_every`` steps and at the end. Rerunning the same command:

- skips a run whose ``done.json`` already covers the budget;
- resumes a stopped (or shorter) run from its last snapshot, dropping CSV rows
  logged after it, so the logs read as if the run had never stopped;
- refuses to resume when the saved settings differ (another --out, or delete the run).

Both evaluation and snapshot happen at the start of the next rollout, i.e. after
step ``t``'s transition is stored and its gradient step taken, so a snapshot at
``t`` is exactly the learner that step ``t + 1`` starts from.
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from confounded_envs.benchmark.config import DEVIATIONS, RunConfig
from confounded_envs.benchmark.envs import env_key, make_eval_env, make_train_env, shaping_info
from confounded_envs.benchmark.evaluation import eval_index_of, evaluate_policy, resume_seed
from confounded_envs.benchmark.results import (
    CONFIG_FILE,
    DONE_FILE,
    ResultWriter,
    read_done,
    run_dir,
)
from confounded_envs.benchmark.sac import SplitLRSAC, make_sac, without_log_folder
from confounded_envs.errors import UserError

__all__ = ["JobResult", "run_job", "find_snapshot", "save_snapshot"]

SNAPSHOT, SNAPSHOT_TMP, SNAPSHOT_OLD = "snapshot", "snapshot.tmp", "snapshot.old"


@dataclass
class JobResult:
    """What happened to one job."""

    env: str
    method: str
    seed: int
    run_dir: str
    status: str  # "finished" | "skipped" | "failed"
    timesteps: int = 0
    resumed_from: int | None = None
    wall_s: float = 0.0
    error: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# -- snapshots -------------------------------------------------------------------------
def save_snapshot(model: SplitLRSAC, directory: Path, state: dict[str, Any]) -> None:
    """Write ``directory/snapshot`` so that a crash at any point leaves one complete snapshot.

    The new snapshot is built aside and swapped in; ``state.json`` is written last and
    marks a snapshot as complete.
    """
    tmp, cur, old = directory / SNAPSHOT_TMP, directory / SNAPSHOT, directory / SNAPSHOT_OLD
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    model.save(tmp / "model.zip")
    model.save_replay_buffer(tmp / "replay_buffer.pkl")
    (tmp / "state.json").write_text(json.dumps(state))
    if cur.exists():
        shutil.rmtree(old, ignore_errors=True)
        cur.rename(old)
    tmp.rename(cur)
    shutil.rmtree(old, ignore_errors=True)


def find_snapshot(directory: Path) -> Path | None:
    """The newest complete snapshot of a run directory (the old one if a swap was cut short)."""
    for name in (SNAPSHOT, SNAPSHOT_OLD):
        if (directory / name / "state.json").is_file():
            return directory / name
    return None


def _load_snapshot(snapshot: Path, env: Any, cfg: RunConfig) -> tuple[SplitLRSAC, dict[str, Any]]:
    state = json.loads((snapshot / "state.json").read_text())
    model = SplitLRSAC.load(snapshot / "model.zip", env=env, device=cfg.sac.device)
    model.load_replay_buffer(snapshot / "replay_buffer.pkl")
    # The env restarts with a new episode; seed it and the RNGs from (seed, step) so a
    # resumed run is reproducible from its snapshot.
    model.set_random_seed(resume_seed(cfg.seed, state["timesteps"]))
    return model, state


# -- the callback ----------------------------------------------------------------------
class ProtocolCallback(BaseCallback):
    """Logs training episodes' true returns; evaluates and snapshots on schedule."""

    def __init__(
        self,
        cfg: RunConfig,
        writer: ResultWriter,
        eval_env: Any,
        episodes: int,
        progress: str = "none",
    ):
        super().__init__()
        self.cfg, self.writer, self.eval_env = cfg, writer, eval_env
        self.episodes, self.progress = episodes, progress
        self.tag = f"{env_key(cfg.env_id, cfg.method)}/{cfg.method}/seed{cfg.seed}"
        self._eval_index: int | None = None  # the evaluation that fell due, not yet run
        self._snapshot_due_now = False
        self._bar = None

    def _on_training_start(self) -> None:
        n = self.training_env.num_envs
        self._ret, self._shaped, self._len = np.zeros(n), np.zeros(n), np.zeros(n, dtype=int)
        if self.progress == "bar":
            from tqdm.auto import tqdm

            self._bar = tqdm(
                total=self.cfg.total_steps,
                initial=self.model.num_timesteps,
                desc=self.tag,
                unit="step",
                mininterval=1.0,
                dynamic_ncols=True,
            )

    def _on_step(self) -> bool:
        rewards, dones, infos = self.locals["rewards"], self.locals["dones"], self.locals["infos"]
        t = self.model.num_timesteps
        for i, info in enumerate(infos):
            self._ret[i] += float(info.get("original_reward", rewards[i]))
            self._shaped[i] += float(rewards[i])
            self._len[i] += 1
            if dones[i]:
                self.writer.write_train_episode(
                    t, self.episodes, self._ret[i], self._len[i], self._shaped[i]
                )
                self.episodes += 1
                self._ret[i] = self._shaped[i] = self._len[i] = 0
        if self._eval_due(t):
            self._eval_index = eval_index_of(t, self.cfg.eval_every)
        self._snapshot_due_now = self._snapshot_due_now or self._snapshot_due(t)
        if self._bar is not None:
            self._bar.update(len(infos))
        return True

    # Evaluation and snapshot wait for the next rollout (or the end of training), so the
    # gradient steps of step t are done: see the module docstring. With train_freq > 1
    # that is the end of the rollout in which they fell due.
    def _on_rollout_start(self) -> None:
        self._flush()

    def _on_training_end(self) -> None:
        self._flush()
        if self._bar is not None:
            self._bar.close()

    def _eval_due(self, t: int) -> bool:
        return t % self.cfg.eval_every == 0 or t >= self.cfg.total_steps

    def _snapshot_due(self, t: int) -> bool:
        return t % self.cfg.snapshot_every == 0 or t >= self.cfg.total_steps

    def _flush(self) -> None:
        t = self.model.num_timesteps
        if self._eval_index is not None:
            self._evaluate(t, self._eval_index)
            self._eval_index = None
        if self._snapshot_due_now:
            self.writer.sync()  # the rows up to t on disk before the snapshot that resumes at t
            model = cast(SplitLRSAC, self.model)  # run_job trains a SplitLRSAC
            save_snapshot(model, self.writer.dir, {"timesteps": t, "episodes": self.episodes})
            self._snapshot_due_now = False

    def _evaluate(self, t: int, index: int) -> None:
        returns = evaluate_policy(
            lambda obs: self.model.predict(obs, deterministic=True)[0],
            self.eval_env,
            n_episodes=self.cfg.eval_episodes,
            run_seed=self.cfg.seed,
            eval_index=index,
        )
        self.writer.write_eval(t, returns)
        msg = f"[{self.tag}] step {t}: eval return {returns.mean():.1f} +- {returns.std():.1f}"
        if self._bar is not None:
            self._bar.set_postfix_str(f"eval {returns.mean():.1f}")
        elif self.progress == "log":
            print(msg, file=sys.stderr, flush=True)


# -- the job ---------------------------------------------------------------------------
def _check_compatible(directory: Path, cfg: RunConfig, applied: dict[str, Any]) -> None:
    """Refuse to continue a run that was made with other settings."""
    path = directory / CONFIG_FILE
    if not path.is_file():
        return
    saved = json.loads(path.read_text())
    old, new = RunConfig.from_dict(saved).identity(), cfg.identity()
    diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
    if saved.get("applied", {}).get("potential_sha256") != applied.get("potential_sha256"):
        diff.append("potential (checkpoint file changed)")
    if diff:
        raise UserError(
            f"{directory} holds a run with other settings ({', '.join(diff)}); resuming would "
            "mix them. Use another --out, or delete that run directory to start it over."
        )


def _versions() -> dict[str, str]:
    import stable_baselines3
    import torch

    import confounded_envs

    return {
        "confounded_envs": confounded_envs.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
    }


def run_job(cfg: RunConfig, progress: str = "none") -> JobResult:
    """Train, evaluate and log one job; resume it or skip it when it was run before.

    Args:
        cfg: the job.
        progress: ``"bar"`` (tqdm over steps), ``"log"`` (a line per evaluation) or ``"none"``.
    """
    key = env_key(cfg.env_id, cfg.method)
    directory = run_dir(cfg.out, key, cfg.method, cfg.seed)
    result = JobResult(key, cfg.method, cfg.seed, str(directory), "skipped")
    done = read_done(directory)
    if done and done["timesteps"] >= cfg.total_steps:
        result.timesteps = done["timesteps"]
        return result

    start_time = time.time()
    env = make_train_env(cfg)
    eval_env = None
    try:
        eval_env = make_eval_env(
            cfg.env_id,
            cfg.method,
            frame_stack=cfg.frame_stack,
            max_episode_steps=cfg.max_episode_steps,
        )
        applied = shaping_info(env)
        snapshot = find_snapshot(directory)
        if snapshot is not None:
            _check_compatible(directory, cfg, applied)
        writer = ResultWriter(cfg.out, key, cfg.method, cfg.seed, fresh=snapshot is None)
        writer.save_config(
            {
                **cfg.to_dict(),
                "env_key": key,
                "applied": applied,
                "versions": _versions(),
                "deviations": DEVIATIONS,
            }
        )
        (directory / DONE_FILE).unlink(missing_ok=True)  # a larger budget: not done any more
        if snapshot is None:
            model, start, episodes = make_sac(cfg.sac, env, cfg.seed), 0, 0
        else:
            model, state = _load_snapshot(snapshot, env, cfg)
            start, episodes = state["timesteps"], state["episodes"]
            writer.truncate(start)
            result.resumed_from = start
        if start < cfg.total_steps:
            without_log_folder(model)
            callback = ProtocolCallback(cfg, writer, eval_env, episodes, progress)
            model.learn(
                cfg.total_steps - start, callback=callback, reset_num_timesteps=snapshot is None
            )
        result.timesteps = int(model.num_timesteps)
        result.wall_s = time.time() - start_time
        writer.mark_done(result.timesteps, wall_s=round(result.wall_s, 1))
        result.status = "finished"
        return result
    finally:
        env.close()
        if eval_env is not None:
            eval_env.close()
