"""What every engine shares in running a job: skip when done, refuse a resume with other
settings, write ``config.json``, mark the run done.

An engine (``benchmark/engines/``) trains prepared jobs (:class:`JobContext`): the
train and eval envs built, the newest snapshot found and checked, the CSV writer
opened. Rerunning the same command:

- skips a run whose ``done.json`` already covers the budget;
- resumes a stopped (or shorter) run from its last snapshot, dropping CSV rows
  logged after it, so the logs read as if the run had never stopped;
- refuses to resume when the saved settings differ (another --out, or delete the run).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym

from confounded_envs.benchmark.config import RunConfig, deviations
from confounded_envs.benchmark.envs import env_key, make_eval_env, make_train_env, shaping_info
from confounded_envs.benchmark.results import (
    CONFIG_FILE,
    DONE_FILE,
    ResultWriter,
    read_done,
    run_dir,
)
from confounded_envs.benchmark.snapshots import find_snapshot, snapshot_step
from confounded_envs.provenance import (
    FIT_LIBRARIES,
    library_versions,
    mixed_versions,
    source_revision,
)
from confounded_envs.resume import (
    MixedResumeError,
    changed_settings,
    lock_work_dir,
    refuse_mixed_resume,
)

if TYPE_CHECKING:
    import numpy as np

    from confounded_envs.benchmark.tensorboard import TensorBoardLog

__all__ = [
    "JobResult",
    "JobContext",
    "prepare_job",
    "check_compatible",
    "refuse_other_versions",
    "run_dir_of",
    "versions",
]


def run_dir_of(cfg: RunConfig) -> Path:
    """The run folder of job ``cfg``: ``OUT/<env key>/<method>/seed<k>`` (for ``full`` the
    env key is the base task, :func:`~confounded_envs.benchmark.envs.env_key`)."""
    return run_dir(cfg.out, env_key(cfg.env_id, cfg.method), cfg.method, cfg.seed)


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

    @classmethod
    def of(cls, cfg: RunConfig, status: str, **kw: Any) -> JobResult:
        key = env_key(cfg.env_id, cfg.method)
        return cls(key, cfg.method, cfg.seed, str(run_dir_of(cfg)), status, **kw)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class JobContext:
    """A job ready to train: its envs, its newest snapshot (or None), its CSV writer and
    (with ``--tensorboard-log``) its TensorBoard run. Engines log through its ``log_*``
    methods, so both engines write the same CSV rows and TensorBoard scalars."""

    cfg: RunConfig
    env: gym.Env
    eval_env: gym.Env
    snapshot: Path | None
    writer: ResultWriter
    result: JobResult
    applied: dict[str, Any] = field(default_factory=dict)
    start_time: float = field(default_factory=time.time)
    lock_fd: int | None = None
    tb: TensorBoardLog | None = None

    def log_eval(self, t: int, returns: np.ndarray) -> None:
        self.writer.write_eval(t, returns)
        if self.tb is not None:
            self.tb.eval(t, returns)

    def log_episode(
        self, t: int, episode: int, ret: float, length: int, shaped: float, shaping_sq: float
    ) -> None:
        """A training episode: true and shaped return, length, sum of squared shaping terms."""
        self.writer.write_train_episode(t, episode, ret, length, shaped)
        if self.tb is not None:
            self.tb.episode(t, ret, length, shaped, shaping_sq)

    def log_losses(self, t: int, losses: dict[str, float]) -> None:
        if self.tb is not None:
            self.tb.losses(t, losses)

    def sync(self) -> None:
        """The logs up to now on disk (before a snapshot that resumes here)."""
        self.writer.sync()
        if self.tb is not None:
            self.tb.flush()

    def finish(self, timesteps: int) -> JobResult:
        """Mark the run done at ``timesteps``; the result to report."""
        self.result.timesteps = timesteps
        self.result.wall_s = time.time() - self.start_time
        self.writer.mark_done(timesteps, wall_s=round(self.result.wall_s, 1))
        self.result.status = "finished"
        return self.result

    def close(self) -> None:
        self.env.close()
        self.eval_env.close()
        if self.tb is not None:
            self.tb.close()
            self.tb = None
        if self.lock_fd is not None:
            os.close(self.lock_fd)  # releases the lock
            self.lock_fd = None


def check_compatible(
    directory: Path, cfg: RunConfig, applied: dict[str, Any], engine: dict[str, Any] | None = None
) -> None:
    """Refuse to continue a run that was made with other settings.

    Besides the settings asked for, what was applied must agree: the potential's file,
    and the precision the engine applied (bf16 asked on a CPU without it ran fp32; the
    same command on a CPU with it must not continue that run in bf16).
    """
    path = directory / CONFIG_FILE
    if not path.is_file():
        return
    saved = json.loads(path.read_text())
    refuse_other_versions(directory, saved.get("versions", {}))
    diff = changed_settings(RunConfig.from_dict(saved).identity(), cfg.identity())
    if saved.get("applied", {}).get("potential_sha256") != applied.get("potential_sha256"):
        diff.append("potential (checkpoint file changed)")
    if saved.get("applied", {}).get("constant") != applied.get("constant"):
        diff.append("the constant potential's c")
    was = saved.get("engine_applied", {}).get("precision_applied")
    now = (engine or {}).get("precision_applied")
    if was is not None and was != now:
        diff.append(f"precision applied ({was} then, {now} now)")
    refuse_mixed_resume(directory, diff)


def refuse_other_versions(directory: Path, saved: dict[str, str]) -> None:
    """Refuse to continue a run under other library versions (a new machine's pip may
    pick a newer mujoco): half a run on each would be neither's numbers."""
    refusal = mixed_versions(directory, saved, versions(), "run", directory / CONFIG_FILE)
    if refusal:
        raise MixedResumeError(refusal)


def versions() -> dict[str, str]:
    """The libraries that decide a run's numbers, and the source's git commit when known."""
    out = library_versions((*FIT_LIBRARIES, "stable-baselines3"))
    revision = source_revision()
    return {**out, "git": revision} if revision else out


def prepare_job(
    cfg: RunConfig, engine_applied: dict[str, Any] | None = None
) -> JobContext | JobResult:
    """The job ready to train, or its ``skipped`` result when its run is already done.

    Builds the envs, finds and checks the snapshot, writes ``config.json`` (the run's
    settings, what was applied, versions, the engine's deviations) and drops the done
    marker of a run that continues to a larger budget.
    """
    key = env_key(cfg.env_id, cfg.method)
    directory = run_dir_of(cfg)
    done = read_done(directory)
    if done and done["timesteps"] >= cfg.total_steps:
        return JobResult.of(cfg, "skipped", timesteps=done["timesteps"])
    with contextlib.ExitStack() as cleanup:  # undone in reverse if anything below raises
        lock = lock_work_dir(directory, "trained")
        cleanup.callback(os.close, lock)
        env = make_train_env(cfg)
        cleanup.callback(env.close)
        eval_env = make_eval_env(
            cfg.env_id, cfg.method, frame_stack=cfg.frame_stack,
            max_episode_steps=cfg.max_episode_steps,
        )  # fmt: skip
        cleanup.callback(eval_env.close)
        applied = shaping_info(env)
        snapshot = find_snapshot(directory)
        if snapshot is not None:
            check_compatible(directory, cfg, applied, engine_applied)
        else:  # nothing to resume: leftovers of an earlier start go
            for stale in ("snapshot.tmp", "buffer"):
                shutil.rmtree(directory / stale, ignore_errors=True)
        writer = ResultWriter(cfg.out, key, cfg.method, cfg.seed, fresh=snapshot is None)
        writer.save_config(
            {
                **cfg.to_dict(),
                "env_key": key,
                "applied": applied,
                "engine_applied": engine_applied or {},
                "versions": versions(),
                "deviations": deviations(cfg.engine, cfg.sac.residual_blocks),
            }
        )
        (directory / DONE_FILE).unlink(missing_ok=True)  # a larger budget: not done any more
        tb = None
        if cfg.tensorboard_log:
            from confounded_envs.benchmark.tensorboard import TensorBoardLog

            tb = TensorBoardLog(cfg.tensorboard_log, key, cfg.method, cfg.seed,
                                resume_step=snapshot_step(snapshot))  # fmt: skip
            cleanup.callback(tb.close)
        job = JobContext(cfg, env, eval_env, snapshot, writer, JobResult.of(cfg, "skipped"),
                         applied, lock_fd=lock, tb=tb)  # fmt: skip
        cleanup.pop_all()  # the job owns them now: JobContext.close releases them
    return job
