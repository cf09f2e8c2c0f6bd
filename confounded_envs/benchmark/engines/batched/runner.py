"""The batched engine's protocol loop: the seeds of one process step in lockstep.

Every seed (a prepared job: its own env, eval env, buffer, RNG streams and run folder)
takes one env step per step ``t``; then one stacked gradient step updates every seed.
Evaluation and snapshots fall at the same steps as in the SB3 engine: after step
``t``'s transition is stored and its gradient step taken. A snapshot also ends the
running training episodes, as a truncation would, and reseeds the envs from
``(seed, t)``; a resumed run does the same on loading, so it is bit-identical to one
that never stopped.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
import torch

from confounded_envs.benchmark.engines.batched.buffer import FIELDS, ReplayBuffer
from confounded_envs.benchmark.engines.batched.policy import to_env
from confounded_envs.benchmark.engines.batched.precision import resolve_precision
from confounded_envs.benchmark.engines.batched.sac import BatchedSAC, SACHyper
from confounded_envs.benchmark.engines.batched.snapshot import (
    StackedLearner,
    delete_buffer,
    load_seed,
    save_seed,
)
from confounded_envs.benchmark.evaluation import eval_index_of, eval_seeds, resume_seed
from confounded_envs.benchmark.runner import JobContext
from confounded_envs.benchmark.tensorboard import LOSS_EVERY
from confounded_envs.errors import UserError

__all__ = [
    "run_batched", "engine_settings", "resolve_device", "start_members", "common_start",
    "log_evals",
]  # fmt: skip

_BUFFER_RNG_TAG = 0xB0F  # the seed's numpy stream (warm-up actions, batch indices)


def resolve_device(device: str) -> torch.device:
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise UserError(f"--device {device}: torch sees no CUDA device; use --device cpu")
    return dev


def engine_settings(precision: str, device: str) -> dict[str, str]:
    """What the engine applies (for config.json): the device and the precision."""
    dev = resolve_device(device)
    return {"device": str(dev), "precision_applied": resolve_precision(precision, dev)}


@dataclass
class _Seed:
    """One seed's moving parts in the loop."""

    job: JobContext
    buffer: ReplayBuffer
    obs: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ret: float = 0.0
    shaped: float = 0.0
    shaping_sq: float = 0.0  # sum of squared shaping terms (TensorBoard's shaping std)
    length: int = 0
    episodes: int = 0
    start: int = 0  # the step it continues from (0: a fresh run)

    def reset(self, seed: int | None) -> None:
        self.obs, _ = self.job.env.reset(seed=seed)
        self.ret = self.shaped = self.shaping_sq = 0.0
        self.length = 0

    def end_episode(self, t: int) -> None:
        self.job.log_episode(t, self.episodes, self.ret, self.length, self.shaped, self.shaping_sq)
        self.episodes += 1


_S = TypeVar("_S", bound=_Seed)


def _dims(jobs: Sequence[JobContext]) -> tuple[int, int]:
    shapes = {(j.env.observation_space.shape, j.env.action_space.shape) for j in jobs}
    if len(shapes) != 1:
        names = ", ".join(f"{j.cfg.env_id}/{j.cfg.method}" for j in jobs)
        raise UserError(f"one batched process needs equal observation and action sizes: {names}")
    ((obs_shape, act_shape),) = shapes
    return int(np.prod(obs_shape)), int(np.prod(act_shape))  # type: ignore[arg-type]


def _hyper(jobs: Sequence[JobContext]) -> SACHyper:
    return SACHyper.from_config(jobs[0].cfg.sac)


def _setup(
    jobs: Sequence[JobContext], applied: dict[str, str]
) -> tuple[BatchedSAC, list[_Seed], int]:
    obs_dim, act_dim = _dims(jobs)
    cfg = jobs[0].cfg
    seeds = [j.cfg.seed for j in jobs]
    sac = BatchedSAC(obs_dim, act_dim, seeds, _hyper(jobs), applied["device"],
                     applied["precision_applied"])  # fmt: skip
    members = start_members(jobs, sac, lambda job, rng: _Seed(job, ReplayBuffer(
        obs_dim, act_dim, cfg.sac.buffer_size, rng)))  # fmt: skip
    return sac, members, common_start(members)


def start_members(
    jobs: Sequence[JobContext], sac: StackedLearner, make: Callable[..., _S]
) -> list[_S]:
    """Each job's loop member ``make(job, rng)`` (``rng``: the seed's numpy stream), fresh
    or restored from its snapshot into slot ``i`` of ``sac``, its envs reset as a resume
    does (the batched and the recurrent engines' start alike)."""
    members = []
    for i, job in enumerate(jobs):
        member = make(job, np.random.default_rng([_BUFFER_RNG_TAG, job.cfg.seed]))
        if job.snapshot is None:
            member.reset(job.cfg.seed)
        else:
            state = load_seed(job.writer.dir, sac, i, member.buffer)
            job.writer.truncate(state["timesteps"])
            job.result.resumed_from = member.start = state["timesteps"]
            member.episodes = state["episodes"]
            member.reset(resume_seed(job.cfg.seed, state["timesteps"]))
        members.append(member)
    return members


def common_start(members: Sequence[_Seed]) -> int:
    """The step the process's seeds continue from (lockstep: one for all of them)."""
    starts = {m.start for m in members}
    if len(starts) != 1:
        raise UserError(f"the seeds of one process must resume at one step, got {starts}")
    return starts.pop()


def _actions(sac: BatchedSAC, members: list[_Seed], t: int, warmup: int) -> np.ndarray:
    if t <= warmup:  # uniform warm-up actions, from each seed's own numpy stream
        return np.stack([m.buffer.rng.uniform(-1, 1, sac.act_dim) for m in members]).astype(
            np.float32
        )
    obs = torch.as_tensor(np.stack([m.obs for m in members])[:, None], device=sac.device)
    return sac.act(obs).squeeze(1).float().cpu().numpy()


def _step_envs(members: list[_Seed], actions: np.ndarray, t: int) -> None:
    for m, a in zip(members, actions, strict=True):
        env = m.job.env
        next_obs, reward, terminated, truncated, info = env.step(to_env(a, env.action_space))
        m.buffer.add(m.obs, a, float(reward), next_obs, bool(terminated))
        true = float(info.get("original_reward", reward))
        m.ret += true
        m.shaped += float(reward)
        m.shaping_sq += (float(reward) - true) ** 2
        m.length += 1
        m.obs = next_obs
        if terminated or truncated:
            m.end_episode(t)
            m.reset(None)


def _batch(sac: BatchedSAC, members: list[_Seed], batch_size: int) -> dict[str, torch.Tensor]:
    parts = [m.buffer.gather(m.buffer.sample_indices(batch_size)) for m in members]
    return {k: torch.from_numpy(np.stack([p[k] for p in parts])).to(sac.device) for k in FIELDS}


def _evaluate(sac: BatchedSAC, members: list[_Seed], t: int, progress: str) -> None:
    """Every seed's deterministic eval episodes, stepped in lockstep across seeds."""
    cfg = members[0].job.cfg
    index = eval_index_of(t, cfg.eval_every)
    seeds = [eval_seeds(m.job.cfg.seed, index, cfg.eval_episodes) for m in members]
    returns = np.zeros((len(members), cfg.eval_episodes))
    for k in range(cfg.eval_episodes):
        obs = [m.job.eval_env.reset(seed=s[k])[0] for m, s in zip(members, seeds, strict=True)]
        live = [True] * len(members)
        while any(live):
            x = torch.as_tensor(np.stack(obs)[:, None], device=sac.device)
            actions = sac.act(x, deterministic=True).squeeze(1).float().cpu().numpy()
            for i, m in enumerate(members):
                if not live[i]:
                    continue
                env = m.job.eval_env
                obs[i], r, term, trunc, info = env.step(to_env(actions[i], env.action_space))
                returns[i, k] += float(info.get("original_reward", r))
                live[i] = not (term or trunc)
    log_evals(members, returns, t, progress, "batched")


def log_evals(
    members: Sequence[_Seed], returns: np.ndarray, t: int, progress: str, engine: str
) -> None:
    """Each seed's eval returns at step ``t`` to its CSV (and a line with ``--progress log``)."""
    for m, r in zip(members, returns, strict=True):
        m.job.log_eval(t, r)
    if progress == "log":
        means = " ".join(f"{r.mean():.1f}" for r in returns)
        tags = ",".join(str(m.job.cfg.seed) for m in members)
        print(f"[{members[0].job.cfg.env_id} {engine} seeds {tags}] step {t}: eval returns "
              f"{means}", file=sys.stderr, flush=True)  # fmt: skip


def _snapshot(sac: BatchedSAC, members: list[_Seed], t: int) -> None:
    for i, m in enumerate(members):
        # End the running episode as a truncation, reseeded as a resume is (also at the
        # end: a run extended from there continues as one that snapshot there).
        if m.length:
            m.end_episode(t)
        m.reset(resume_seed(m.job.cfg.seed, t))
        m.job.sync()  # the rows up to t on disk before the snapshot that resumes at t
        save_seed(m.job.writer.dir, sac, i, m.buffer, {"timesteps": t, "episodes": m.episodes})


def _log_losses(members: list[_Seed], losses: dict[str, torch.Tensor], t: int) -> None:
    """Each seed's latest losses (the actor's from its latest update) to TensorBoard."""
    if all(m.job.tb is None for m in members):
        return  # no transfer from the device when nobody reads them
    values = {k: v.float().cpu().numpy() for k, v in losses.items()}
    for i, m in enumerate(members):
        m.job.log_losses(t, {k: float(v[i]) for k, v in values.items()})


def run_batched(jobs: Sequence[JobContext], applied: dict[str, str], progress: str = "none") -> int:
    """Train prepared jobs of equal settings (all but the seed and arm) as one stack.

    Returns:
        the step every seed reached.
    """
    cfg = jobs[0].cfg
    sac, members, start = _setup(jobs, applied)
    bar = None
    if progress == "bar":
        from tqdm.auto import tqdm

        bar = tqdm(total=cfg.total_steps, initial=start, unit="step", mininterval=1.0,
                   desc=f"{jobs[0].result.env}/{cfg.method} batched x{len(jobs)}",
                   dynamic_ncols=True)  # fmt: skip
    losses: dict[str, torch.Tensor] = {}
    for t in range(start + 1, cfg.total_steps + 1):
        _step_envs(members, _actions(sac, members, t, cfg.sac.learning_starts), t)
        if t > cfg.sac.learning_starts:
            losses.update(sac.update(_batch(sac, members, cfg.sac.batch_size)))
            if t % LOSS_EVERY == 0:
                _log_losses(members, losses, t)
        final = t == cfg.total_steps
        if t % cfg.eval_every == 0 or final:
            _evaluate(sac, members, t, progress)
        if t % cfg.snapshot_every == 0 or final:
            _snapshot(sac, members, t)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    if not cfg.keep_buffers:
        for m in members:
            delete_buffer(m.job.writer.dir)
    return max(start, cfg.total_steps)
