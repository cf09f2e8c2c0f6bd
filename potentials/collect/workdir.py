"""The SAC work dir ``<out-dir>/<task>/``: its settings, ``state.json`` and checkpoints.

``state.json`` says which files are current: ``latest`` (model and replay buffer of
the newest checkpoint), ``snapshots`` (one model per level budget) and ``timesteps``.
Checkpoints are written under fresh names, then ``state.json``, then the old files
are deleted, so a kill at any point leaves a valid pair to resume from.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from confounded_envs.errors import UserError
from confounded_envs.resume import changed_settings, refuse_mixed_resume
from potentials.atomic import atomic_json
from potentials.diskfull import disk_full_is_user_error

__all__ = ["SacRun", "default_out_dir", "load_state", "save_checkpoint"]


def default_out_dir() -> Path:
    """``$XDG_CACHE_HOME/confounded-envs/collect`` (default ``~/.cache/...``).

    Why not the working directory: the work dir holds hours of resumable SAC state
    (models, replay buffers); a cache outside any checkout survives a fresh clone.
    """
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "confounded-envs" / "collect"


@dataclass(frozen=True)
class SacRun:
    """The validated settings of one SAC collection."""

    base_id: str
    levels: list[str]
    budgets: list[int]
    steps_per_level: int | None
    episodes_per_level: int | None
    seed: int
    work: Path
    checkpoint_every: int
    ref_episodes: int
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    sac_kwargs: dict[str, Any] = field(default_factory=dict)

    @property
    def max_budget(self) -> int:
        return self.budgets[-1]

    @property
    def config(self) -> dict[str, Any]:
        """What must match for a work dir to be resumed (the budgets may change)."""
        return {
            "task": self.base_id,
            "seed": self.seed,
            "sac_kwargs": self.sac_kwargs,
            "env_kwargs": self.env_kwargs,
        }

    @property
    def targets(self) -> list[int]:
        """Step counts to train to: every checkpoint and every budget, in order."""
        every = range(self.checkpoint_every, self.max_budget, self.checkpoint_every)
        return sorted(set(self.budgets) | set(every))


def load_state(run: SacRun) -> dict[str, Any]:
    """The work dir's state (a fresh one if none), refusing a dir of other settings."""
    p = run.work / "state.json"
    state = json.loads(p.read_text()) if p.is_file() else None
    if state is not None:
        changed = changed_settings(state["config"], run.config)
        refuse_mixed_resume(run.work, changed, "collection", fix="another --out-dir")
    state = state or {"config": run.config, "timesteps": 0, "snapshots": {}, "latest": None}
    for b in run.budgets:
        if b < state["timesteps"] and str(b) not in state["snapshots"]:
            raise UserError(
                f"budget {b} is below the {state['timesteps']} steps already trained in "
                f"{run.work} and has no snapshot; use another --out-dir for these budgets."
            )
    return state


def _save_model(model: Any, path: Path, buffer: bool = False) -> None:
    with disk_full_is_user_error(path, cleanup=[path]):
        (model.save_replay_buffer if buffer else model.save)(path)


def save_checkpoint(
    model: Any, run: SacRun, state: dict[str, Any], snapshot_at: int | None
) -> None:
    """Save the model (and the snapshot of budget ``snapshot_at``) and update ``state``."""
    t, work = model.num_timesteps, run.work
    if snapshot_at is not None:
        _save_model(model, work / f"snapshot_{snapshot_at}.zip")
        state["snapshots"][str(snapshot_at)] = f"snapshot_{snapshot_at}.zip"
    m_name, b_name = f"latest_{t}.zip", f"replay_buffer_{t}.pkl"
    _save_model(model, work / m_name)
    _save_model(model, work / b_name, buffer=True)
    old = state["latest"]
    state.update(timesteps=t, latest={"model": m_name, "buffer": b_name})
    atomic_json(work / "state.json", state)
    if old and old["model"] != m_name:
        for f in (old["model"], old["buffer"]):
            (work / f).unlink(missing_ok=True)
