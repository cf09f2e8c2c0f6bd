"""The recurrent engine's protocol loop: the batched engine's, with a memory per seed.

The seeds of one process step in lockstep as in the batched engine
(``engines/batched/runner.py``: the same warm-up, evaluation and snapshot steps, the
same snapshot truncation and reseeding, so a resumed run is bit-identical). What is
added: each seed's actor carries its encoder's state and its previous action and
reward, all reset to zero at **every** episode start, in training and in evaluation;
the encoder reads every step, the warm-up's included, so the policy's first own action
already knows the episode so far. A gradient step samples ``seq_batch`` segments of
``seq_len`` transitions a seed (``buffer.py``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from confounded_envs.benchmark.engines.batched.policy import to_env
from confounded_envs.benchmark.engines.batched.runner import (
    _dims,
    _log_losses,
    _Seed,
    _snapshot,
    common_start,
    log_evals,
    resolve_device,
    start_members,
)
from confounded_envs.benchmark.engines.batched.sac import SACHyper
from confounded_envs.benchmark.engines.batched.snapshot import delete_buffer
from confounded_envs.benchmark.engines.recurrent.buffer import SequenceBuffer
from confounded_envs.benchmark.engines.recurrent.sac import RecurrentSAC, step_input
from confounded_envs.benchmark.evaluation import eval_index_of, eval_seeds
from confounded_envs.benchmark.plan import check_seq_len
from confounded_envs.benchmark.runner import JobContext
from confounded_envs.benchmark.tensorboard import LOSS_EVERY

__all__ = ["run_recurrent", "recurrent_settings"]


def recurrent_settings(device: str) -> dict[str, str]:
    """What the engine applies (for config.json): the device; fp32 always."""
    return {"device": str(resolve_device(device)), "precision_applied": "fp32"}


@dataclass
class _Memory(_Seed):
    """A seed of the loop, with what its actor remembers of the running episode."""

    prev_action: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    prev_reward: float = 0.0
    state: torch.Tensor = field(default_factory=lambda: torch.zeros(0))

    def reset(self, seed: int | None) -> None:
        super().reset(seed)
        self.prev_action = np.zeros(self.buffer.act_dim, np.float32)
        self.prev_reward = 0.0
        self.state = torch.zeros(0)  # zeros of the encoder's size at the next step


def _inputs(
    members: Sequence[_Memory], obs: Sequence[np.ndarray], sac: RecurrentSAC
) -> torch.Tensor:
    o = torch.as_tensor(np.stack(obs)[:, None], device=sac.device)
    a = torch.as_tensor(np.stack([m.prev_action for m in members])[:, None], device=sac.device)
    r = torch.tensor([[m.prev_reward] for m in members], dtype=torch.float32, device=sac.device)
    return step_input(o, a, r)


def _states(members: Sequence[_Memory], sac: RecurrentSAC) -> torch.Tensor:
    zero = torch.zeros(1, sac.hidden, device=sac.device)
    return torch.stack([m.state if m.state.numel() else zero for m in members])


def _setup(
    jobs: Sequence[JobContext], applied: dict[str, str]
) -> tuple[RecurrentSAC, list[_Memory], int]:
    obs_dim, act_dim = _dims(jobs)
    cfg = jobs[0].cfg
    sac = RecurrentSAC(obs_dim, act_dim, [j.cfg.seed for j in jobs],
                       SACHyper.from_config(cfg.sac), applied["device"])  # fmt: skip
    members = start_members(jobs, sac, lambda job, rng: _Memory(job, SequenceBuffer(
        obs_dim, act_dim, cfg.sac.buffer_size, rng)))  # fmt: skip
    return sac, members, common_start(members)


def _act(sac: RecurrentSAC, members: list[_Memory], t: int, warmup: int) -> np.ndarray:
    states = sac.observe(_inputs(members, [m.obs for m in members], sac), _states(members, sac))
    for m, s in zip(members, states, strict=True):
        m.state = s
    if t <= warmup:  # uniform warm-up actions, from each seed's own numpy stream
        return np.stack([m.buffer.rng.uniform(-1, 1, sac.act_dim) for m in members]).astype(
            np.float32
        )
    return sac.act(states).squeeze(1).cpu().numpy()


def _step_envs(members: list[_Memory], actions: np.ndarray, t: int) -> None:
    for m, a in zip(members, actions, strict=True):
        env = m.job.env
        next_obs, reward, terminated, truncated, info = env.step(to_env(a, env.action_space))
        m.buffer.add_step(m.obs, a, float(reward), next_obs, bool(terminated),  # type: ignore[attr-defined]
                          m.prev_action, m.prev_reward, m.episodes)  # fmt: skip
        m.ret += float(info.get("original_reward", reward))
        m.shaped += float(reward)
        m.length += 1
        m.obs, m.prev_action, m.prev_reward = next_obs, a, float(reward)
        if terminated or truncated:
            m.end_episode(t)
            m.reset(None)


def _batch(
    sac: RecurrentSAC, members: list[_Memory], seq_batch: int, seq_len: int
) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    parts = [m.buffer.sample_segments(seq_batch, seq_len) for m in members]  # type: ignore[attr-defined]
    fields = [k for k in parts[0][0] if k != "episode"]
    batch = {k: torch.from_numpy(np.stack([p[0][k] for p in parts])).to(sac.device) for k in fields}
    return batch, torch.from_numpy(np.stack([p[1] for p in parts])).to(sac.device)


def _evaluate(sac: RecurrentSAC, members: list[_Memory], t: int, progress: str) -> None:
    """Every seed's deterministic eval episodes in lockstep, each from a fresh memory."""
    cfg = members[0].job.cfg
    index = eval_index_of(t, cfg.eval_every)
    seeds = [eval_seeds(m.job.cfg.seed, index, cfg.eval_episodes) for m in members]
    returns = np.zeros((len(members), cfg.eval_episodes))
    for k in range(cfg.eval_episodes):
        obs = [m.job.eval_env.reset(seed=s[k])[0] for m, s in zip(members, seeds, strict=True)]
        prev_a = torch.zeros(len(members), 1, sac.act_dim, device=sac.device)
        prev_r = torch.zeros(len(members), 1, device=sac.device)
        state = sac.initial_state()
        live = [True] * len(members)
        while any(live):
            x = step_input(
                torch.as_tensor(np.stack(obs)[:, None], device=sac.device), prev_a, prev_r
            )
            state = sac.observe(x, state)
            actions = sac.act(state, deterministic=True)
            prev_a = actions
            for i, m in enumerate(members):
                if not live[i]:
                    continue
                env = m.job.eval_env
                a = actions[i, 0].cpu().numpy()
                obs[i], r, term, trunc, info = env.step(to_env(a, env.action_space))
                prev_r[i, 0] = float(r)
                returns[i, k] += float(info.get("original_reward", r))
                live[i] = not (term or trunc)
    log_evals(members, returns, t, progress, "recurrent")


def run_recurrent(
    jobs: Sequence[JobContext], applied: dict[str, str], progress: str = "none"
) -> int:
    """Train prepared ``recurrent`` jobs of equal settings (all but the seed) as one stack.

    Returns:
        the step every seed reached.
    """
    cfg = jobs[0].cfg
    check_seq_len(cfg.env_id, cfg)  # also where plan_jobs was not the way in
    sac, members, start = _setup(jobs, applied)
    bar = None
    if progress == "bar":
        from tqdm.auto import tqdm

        desc = f"{jobs[0].result.env}/recurrent x{len(jobs)}"
        bar = tqdm(total=cfg.total_steps, initial=start, unit="step", mininterval=1.0,
                   desc=desc, dynamic_ncols=True)  # fmt: skip
    losses: dict[str, torch.Tensor] = {}
    for t in range(start + 1, cfg.total_steps + 1):
        _step_envs(members, _act(sac, members, t, cfg.sac.learning_starts), t)
        if t > cfg.sac.learning_starts:
            batch, mask = _batch(sac, members, cfg.sac.seq_batch, cfg.sac.seq_len)
            losses.update(sac.update(batch, mask))
            if t % LOSS_EVERY == 0:
                _log_losses(members, losses, t)  # type: ignore[arg-type]
        final = t == cfg.total_steps
        if t % cfg.eval_every == 0 or final:
            _evaluate(sac, members, t, progress)
        if t % cfg.snapshot_every == 0 or final:
            _snapshot(sac, members, t)  # type: ignore[arg-type]
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    if not cfg.keep_buffers:
        for m in members:
            delete_buffer(m.job.writer.dir)
    return max(start, cfg.total_steps)
