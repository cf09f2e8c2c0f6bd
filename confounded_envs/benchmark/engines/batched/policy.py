"""One seed's deterministic policy, loaded from its batched run folder (nothing unpickled).

A run folder holds everything the policy needs: ``config.json`` (the nets' sizes, the
precision applied) and ``snapshot/learner.safetensors`` (the seed's slice of the nets),
restored into a one-seed stack with the engine's own :func:`load_seed_tensors`. The
policy acts as the engine's evaluation does: ``tanh`` of the actor's mean, in
``[-1, 1]``, unscaled to the action space's bounds (:func:`to_env`)::

    from confounded_envs.benchmark.engines.batched.policy import load_batched_policy

    policy = load_batched_policy("runs/bench/ConfoundedHopper-v5-mask2/causal/seed0")
    action = policy(obs)  # obs of the env the run trained on

:func:`confounded_envs.benchmark.policies.load_policy` picks this loader or SB3's from a
run's ``config.json``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file

from confounded_envs.benchmark.config import RunConfig
from confounded_envs.benchmark.engines.batched.precision import resolve_precision
from confounded_envs.benchmark.engines.batched.sac import BatchedSAC, SACHyper
from confounded_envs.benchmark.engines.batched.snapshot import LEARNER_FILE, load_seed_tensors
from confounded_envs.benchmark.policies import read_run_config
from confounded_envs.benchmark.snapshots import find_snapshot
from confounded_envs.errors import UserError

__all__ = [
    "BatchedPolicy",
    "load_batched_policy",
    "to_env",
    "read_snapshot",
    "checked_action_space",
]


def to_env(action: np.ndarray, space: Any) -> np.ndarray:
    """``[-1, 1]`` -> the action space's bounds (SB3's unscaling)."""
    return space.low + 0.5 * (action + 1.0) * (space.high - space.low)


class BatchedPolicy:
    """``obs -> action`` of one seed of a batched run (deterministic, in env units).

    Attributes:
        sac: the one-seed stack holding the snapshot (slot 0).
        config: the run's settings (``config.json``).
        timesteps: the step the snapshot was taken at.
        obs_dim, act_dim: the sizes the nets take and give.
    """

    def __init__(
        self, sac: BatchedSAC, obs_dim: int, action_space: Any, config: RunConfig, timesteps: int
    ):
        self.sac, self.action_space = sac, action_space
        self.config, self.timesteps = config, timesteps
        self.obs_dim, self.act_dim = obs_dim, sac.act_dim

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32)[None, None], device=self.sac.device)
        a = self.sac.act(x, deterministic=True)[0, 0].float().cpu().numpy()
        return to_env(a, self.action_space)


def _dims(run: Path, tensors: dict[str, torch.Tensor], residual: bool) -> tuple[int, int]:
    first = "actor.net.input.weight" if residual else "actor.net.hidden.0.weight"
    if first not in tensors or "actor.net.output.weight" not in tensors:
        raise UserError(f"{run}: {LEARNER_FILE} has no {first} (not this engine's actor)")
    return int(tensors[first].shape[0]), int(tensors["actor.net.output.weight"].shape[1]) // 2


def _action_space(cfg: RunConfig) -> Any:
    from confounded_envs.benchmark.envs import make_eval_env

    env = make_eval_env(cfg.env_id, cfg.method, frame_stack=cfg.frame_stack)
    try:
        return env.action_space
    finally:
        env.close()


def read_snapshot(
    run: Path, engine: str
) -> tuple[RunConfig, dict[str, Any], dict[str, Any], dict[str, torch.Tensor]]:
    """A stacked engine's run folder: its config (parsed and raw), and its newest complete
    snapshot's state and tensors (the batched and the recurrent policies' loaders).

    Raises:
        UserError: no ``config.json``, another engine's run, or no snapshot yet.
    """
    cfg, raw = read_run_config(run)
    if cfg.engine != engine:
        raise UserError(f"{run}: trained by engine {cfg.engine!r}, not {engine!r}")
    snapshot = find_snapshot(run)
    if snapshot is None:
        raise UserError(f"{run}: no snapshot (snapshot/state.json) yet")
    state = json.loads((snapshot / "state.json").read_text())
    return cfg, raw, state, load_file(str(snapshot / LEARNER_FILE))


def checked_action_space(run: Path, cfg: RunConfig, space: Any, act_dim: int) -> Any:
    """``space`` (default: the run's eval env's), refused unless it has ``act_dim`` dims."""
    space = _action_space(cfg) if space is None else space
    if int(np.prod(space.shape)) != act_dim:
        raise UserError(f"{run}: the actor gives {act_dim} actions, the action space {space}")
    return space


def load_batched_policy(
    run: str | Path,
    action_space: Any = None,
    device: str | torch.device = "cpu",
    precision: str | None = None,
) -> BatchedPolicy:
    """The deterministic policy of the batched run folder ``run`` (``OUT/<env>/<arm>/seed<k>``).

    Args:
        run: the run folder (its ``config.json`` and newest complete snapshot are read).
        action_space: the Box the actions are unscaled to; default: the run's eval env's.
        device: where the nets go.
        precision: ``"fp32"`` or ``"bf16"``; default: the precision the run applied.

    Raises:
        UserError: no ``config.json``, not a batched run (or an unknown engine), no
            snapshot, or an action space of another size than the nets'.
    """
    run = Path(run)
    cfg, raw, state, tensors = read_snapshot(run, "batched")
    obs_dim, act_dim = _dims(run, tensors, bool(cfg.sac.residual_blocks))
    space = checked_action_space(run, cfg, action_space, act_dim)
    dev = torch.device(device)
    applied = raw.get("engine_applied", {}).get("precision_applied", cfg.precision)
    prec = resolve_precision(precision or applied, dev)
    sac = BatchedSAC(obs_dim, act_dim, [cfg.seed], SACHyper.from_config(cfg.sac), dev, prec)
    load_seed_tensors(sac, 0, tensors, state)
    return BatchedPolicy(sac, obs_dim, space, cfg, int(state["timesteps"]))
