"""The SB3 engine: one (env, method, seed) job a process, SB3's SAC with split learning rates.

A job evaluates every ``eval_every`` steps and snapshots model + replay buffer
every ``snapshot_every`` steps and at the end. Both evaluation and snapshot happen at
the start of the next rollout, i.e. after step ``t``'s transition is stored and its
gradient step taken, so a snapshot at ``t`` is exactly the learner that step ``t + 1``
starts from.

Resuming unpickles the snapshot's ``model.zip`` and ``replay_buffer.pkl`` (SB3's
format): resume only run folders you made.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, cast

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from confounded_envs.benchmark.config import RunConfig
from confounded_envs.benchmark.envs import env_key
from confounded_envs.benchmark.evaluation import eval_index_of, evaluate_policy, resume_seed
from confounded_envs.benchmark.runner import JobContext
from confounded_envs.benchmark.snapshots import write_snapshot
from confounded_envs.benchmark.split_lr_sac import SplitLRSAC, make_sac, without_log_folder
from confounded_envs.benchmark.tensorboard import LOSS_EVERY
from confounded_envs.errors import UserError

__all__ = ["run_sb3_job", "save_snapshot", "BUFFER_FILE"]

BUFFER_FILE = "replay_buffer.pkl"


# -- snapshots -------------------------------------------------------------------------
def save_snapshot(model: SplitLRSAC, directory: Path, state: dict[str, Any]) -> None:
    """Write ``directory/snapshot`` (model.zip, replay_buffer.pkl, state.json), swapped in whole."""

    def fill(tmp: Path) -> None:
        model.save(tmp / "model.zip")
        model.save_replay_buffer(tmp / BUFFER_FILE)
        (tmp / "state.json").write_text(json.dumps(state))

    write_snapshot(directory, fill)


def _load_snapshot(snapshot: Path, env: Any, cfg: RunConfig) -> tuple[SplitLRSAC, dict[str, Any]]:
    state = json.loads((snapshot / "state.json").read_text())
    if not (snapshot / BUFFER_FILE).is_file():
        raise UserError(
            f"{snapshot.parent}: the replay buffer of this run is gone (a finished run deletes "
            "it unless --keep-buffers), so it cannot be extended as it was trained; use "
            "another --out to train a longer run from scratch"
        )
    # SB3 unpickles both files: resume only run folders you made (docs/benchmark.md).
    model = SplitLRSAC.load(snapshot / "model.zip", env=env, device=cfg.sac.device)
    model.load_replay_buffer(snapshot / "replay_buffer.pkl")
    # The env restarts with a new episode; seed it and the RNGs from (seed, step) so a
    # resumed run is reproducible from its snapshot.
    model.set_random_seed(resume_seed(cfg.seed, state["timesteps"]))
    return model, state


# -- the callback ----------------------------------------------------------------------
class ProtocolCallback(BaseCallback):
    """Logs training episodes' true returns; evaluates and snapshots on schedule."""

    def __init__(self, job: JobContext, episodes: int, progress: str = "none"):
        super().__init__()
        self.job, self.cfg, self.eval_env = job, job.cfg, job.eval_env
        cfg = job.cfg
        self.episodes, self.progress = episodes, progress
        self.tag = f"{env_key(cfg.env_id, cfg.method)}/{cfg.method}/seed{cfg.seed}"
        self._eval_index: int | None = None  # the evaluation that fell due, not yet run
        self._snapshot_due_now = False
        self._bar = None

    def _on_training_start(self) -> None:
        n = self.training_env.num_envs
        self._ret, self._shaped, self._len = np.zeros(n), np.zeros(n), np.zeros(n, dtype=int)
        self._sq = np.zeros(n)  # sum of squared shaping terms (TensorBoard's shaping std)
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
            true = float(info.get("original_reward", rewards[i]))
            self._ret[i] += true
            self._shaped[i] += float(rewards[i])
            self._sq[i] += (float(rewards[i]) - true) ** 2
            self._len[i] += 1
            if dones[i]:
                self.job.log_episode(
                    t, self.episodes, self._ret[i], self._len[i], self._shaped[i], self._sq[i]
                )
                self.episodes += 1
                self._ret[i] = self._shaped[i] = self._sq[i] = self._len[i] = 0
        if t % LOSS_EVERY == 0 and self.job.tb is not None:
            self._log_losses(t)
        if self._eval_due(t):
            self._eval_index = eval_index_of(t, self.cfg.eval_every)
        self._snapshot_due_now = self._snapshot_due_now or self._snapshot_due(t)
        if self._bar is not None:
            self._bar.update(len(infos))
        return True

    def _log_losses(self, t: int) -> None:
        # SB3 records the latest gradient step's means here (cleared by its dumps, which
        # come after this callback within a step, so they are present after warm-up).
        logged = self.model.logger.name_to_value
        names = {"train/critic_loss": "critic_loss", "train/actor_loss": "actor_loss"}
        self.job.log_losses(t, {v: float(logged[k]) for k, v in names.items() if k in logged})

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
            self.job.sync()  # the rows up to t on disk before the snapshot that resumes at t
            model = cast(SplitLRSAC, self.model)  # run_job trains a SplitLRSAC
            save_snapshot(model, self.job.writer.dir, {"timesteps": t, "episodes": self.episodes})
            self._snapshot_due_now = False

    def _evaluate(self, t: int, index: int) -> None:
        returns = evaluate_policy(
            lambda obs: self.model.predict(obs, deterministic=True)[0],
            self.eval_env,
            n_episodes=self.cfg.eval_episodes,
            run_seed=self.cfg.seed,
            eval_index=index,
        )
        self.job.log_eval(t, returns)
        msg = f"[{self.tag}] step {t}: eval return {returns.mean():.1f} +- {returns.std():.1f}"
        if self._bar is not None:
            self._bar.set_postfix_str(f"eval {returns.mean():.1f}")
        elif self.progress == "log":
            print(msg, file=sys.stderr, flush=True)


# -- the job ---------------------------------------------------------------------------
def run_sb3_job(job: JobContext, progress: str = "none") -> int:
    """Train one prepared job (see :mod:`~confounded_envs.benchmark.runner`); its last step."""
    cfg, writer = job.cfg, job.writer
    if job.snapshot is None:
        model, start, episodes = make_sac(cfg.sac, job.env, cfg.seed), 0, 0
    else:
        model, state = _load_snapshot(job.snapshot, job.env, cfg)
        start, episodes = state["timesteps"], state["episodes"]
        writer.truncate(start)
        job.result.resumed_from = start
    if start < cfg.total_steps:
        without_log_folder(model)
        callback = ProtocolCallback(job, episodes, progress)
        model.learn(
            cfg.total_steps - start, callback=callback, reset_num_timesteps=job.snapshot is None
        )
    if not cfg.keep_buffers:
        (writer.dir / "snapshot" / BUFFER_FILE).unlink(missing_ok=True)
    return int(model.num_timesteps)
