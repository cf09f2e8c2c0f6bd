"""A run folder's trained deterministic policy, whichever engine trained it.

``load_policy(run)`` reads the run's ``config.json`` and picks the loader of its
``engine`` (runs from before engines existed have none: SB3):

- ``batched``: :func:`~confounded_envs.benchmark.engines.batched.policy.load_batched_policy`
  (safetensors + JSON, nothing unpickled);
- ``recurrent``: refused, pointing to
  :func:`~confounded_envs.benchmark.engines.recurrent.policy.load_recurrent_policy`: its
  policy remembers the episode (``reset()``, ``reward(r)``), so it is no ``obs -> action``;
- ``sb3``: ``SplitLRSAC.load`` of the snapshot's ``model.zip``, which **unpickles**: load
  only run folders you made (as for resuming, docs/benchmark.md).

Either way the policy maps one observation of the env the run trained on (``full``: the
base task's) to an action in that env's action space. Every refusal is one line naming
the run folder (a :class:`~confounded_envs.errors.UserError`), so a tool walking a
results tree can report a folder and go on.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from confounded_envs.benchmark.config import ENGINES, RunConfig
from confounded_envs.benchmark.snapshots import find_snapshot
from confounded_envs.errors import UserError

__all__ = ["RunPolicy", "load_policy", "read_run_config"]


@dataclass
class RunPolicy:
    """A run's deterministic policy and what it came from.

    Attributes:
        act: ``obs -> action`` in the env's action space.
        config: the run's settings.
        engine: the engine that trained it.
        timesteps: the step of the snapshot loaded.
        obs_dim: the observation size the policy takes.
    """

    act: Callable[[np.ndarray], np.ndarray]
    config: RunConfig
    engine: str
    timesteps: int
    obs_dim: int

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.act(obs)


def read_run_config(run: str | Path) -> tuple[RunConfig, dict[str, Any]]:
    """A run folder's :class:`RunConfig` and its raw ``config.json``.

    Raises:
        UserError: no ``config.json``, or an engine this version does not know.
    """
    path = Path(run) / "config.json"
    if not path.is_file():
        raise UserError(f"{run}: no config.json (not a run folder of the benchmark)")
    raw = json.loads(path.read_text())
    engine = raw.get("engine", "sb3")
    if engine not in ENGINES:
        raise UserError(
            f"{run}: unknown engine {engine!r} in config.json (this version knows "
            f"{', '.join(ENGINES)})"
        )
    return RunConfig.from_dict(raw), raw


def load_policy(run: str | Path, device: str = "cpu", action_space: Any = None) -> RunPolicy:
    """The deterministic policy of the newest complete snapshot of run folder ``run``.

    Args:
        run: ``OUT/<env>/<arm>/seed<k>``.
        device: where the nets go.
        action_space: batched runs: the Box to unscale to (default: the run's eval env's).

    Raises:
        UserError: no ``config.json``, an unknown engine, or no snapshot.
    """
    run = Path(run)
    cfg, _ = read_run_config(run)
    snapshot = find_snapshot(run)
    if snapshot is None:
        raise UserError(f"{run}: no snapshot (snapshot/state.json) yet")
    if cfg.engine == "recurrent":
        raise UserError(
            f"{run}: a recurrent run's policy remembers the episode, so it is no obs -> "
            "action; load it with engines.recurrent.policy.load_recurrent_policy"
        )
    if cfg.engine == "batched":
        from confounded_envs.benchmark.engines.batched.policy import load_batched_policy

        p = load_batched_policy(run, action_space=action_space, device=device)
        return RunPolicy(p, cfg, "batched", p.timesteps, p.obs_dim)
    from confounded_envs.benchmark.split_lr_sac import SplitLRSAC

    model = SplitLRSAC.load(snapshot / "model.zip", device=device)
    shape = model.observation_space.shape or (0,)

    def act(obs: np.ndarray) -> np.ndarray:
        return np.asarray(model.predict(obs, deterministic=True)[0])

    return RunPolicy(act, cfg, "sb3", int(model.num_timesteps), int(np.prod(shape)))
