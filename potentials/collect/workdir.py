"""The SAC work dir ``<out-dir>/<task>/`` (``<task>-v<N>/`` for dataset version N > 0):
its settings, ``state.json`` and checkpoints.

``state.json`` says which files are current: ``latest`` (model and replay buffer of
the newest checkpoint), ``snapshots`` (one model per level budget), ``timesteps``,
and, for a run to target returns, ``reached`` (each level's step and recent return).
Checkpoints are written under fresh names, then ``state.json``, then the old files
are deleted, so a kill at any point leaves a valid pair to resume from.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from confounded_envs.errors import UserError
from confounded_envs.resume import changed_settings, refuse_mixed_resume
from potentials.atomic import atomic_json
from potentials.diskfull import disk_full_is_user_error

__all__ = [
    "RECENT_EPISODES",
    "SacRun",
    "default_out_dir",
    "load_state",
    "resolved_budgets",
    "work_dir",
    "save_checkpoint",
    "save_snapshot",
]

# Episodes in the recent mean return that a level's target is judged on (and logged).
RECENT_EPISODES = 10


def work_dir(out_dir: str | Path, base_id: str, dataset_version: int) -> Path:
    """``<out_dir>/<task>`` (version 0, as before versions) or ``<out_dir>/<task>-v<N>``."""
    return Path(out_dir) / (base_id if dataset_version == 0 else f"{base_id}-v{dataset_version}")


def default_out_dir() -> Path:
    """``$XDG_CACHE_HOME/confounded-envs/collect`` (default ``~/.cache/...``).

    Why not the working directory: the work dir holds hours of resumable SAC state
    (models, replay buffers); a cache outside any checkout survives a fresh clone.
    """
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "confounded-envs" / "collect"


@dataclass(frozen=True)
class SacRun:
    """The validated settings of one SAC collection.

    Each level is a snapshot of one SAC run, taken either at a fixed step count
    (``budgets``) or, with ``target_returns``, at the first episode end where the
    mean return of the last :data:`RECENT_EPISODES` training episodes reaches the
    level's target (D4RL's way of defining a level by its performance). A run to
    targets trains at most ``max_steps``; its ``budgets`` are empty until
    :func:`resolved_budgets` reads them from the work dir.
    """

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
    target_returns: list[float] | None = None
    max_steps: int | None = None
    dataset_version: int = 0
    """the datasets' ``-v<N>``"""

    @property
    def max_budget(self) -> int:
        """The most steps this run trains: its last budget, or its cap to targets."""
        if self.target_returns is not None:
            assert self.max_steps is not None  # _validate sets both
            return self.max_steps
        return self.budgets[-1]

    @property
    def config(self) -> dict[str, Any]:
        """What must match for a work dir to be resumed.

        The budgets (or the cap) may change, and with them the replay buffer's size:
        a resumed buffer that never wrapped is grown to the new size
        (:func:`potentials.collect.train.grow_buffer`), which is the run it would
        have been with that size from the start.
        """
        return {
            "task": self.base_id,
            "seed": self.seed,
            "sac_kwargs": _identity(self.sac_kwargs),
            "env_kwargs": self.env_kwargs,
            # level -> target: renamed or reordered levels are another collection
            "target_returns": (
                None
                if self.target_returns is None
                else dict(zip(self.levels, self.target_returns, strict=True))
            ),
        }

    @property
    def checkpoint_steps(self) -> list[int]:
        """Step counts to train to: every checkpoint and every budget, in order."""
        every = range(self.checkpoint_every, self.max_budget, self.checkpoint_every)
        return sorted(set(self.budgets) | set(every) | {self.max_budget})


# A work dir made before a setting existed reads it as this (see changed_settings).
_CONFIG_DEFAULTS: dict[str, Any] = {"target_returns": None}


def _identity(sac_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The SAC settings a resume must match: all but the buffer size (see ``config``)."""
    return {k: v for k, v in sac_kwargs.items() if k != "buffer_size"}


def load_state(run: SacRun) -> dict[str, Any]:
    """The work dir's state (a fresh one if none), refusing a dir of other settings."""
    p = run.work / "state.json"
    state = json.loads(p.read_text()) if p.is_file() else None
    if state is not None:
        saved = {**state["config"], "sac_kwargs": _identity(state["config"]["sac_kwargs"])}
        changed = changed_settings(saved, run.config, defaults=_CONFIG_DEFAULTS)
        refuse_mixed_resume(run.work, changed, "collection", fix="another --out-dir")
    state = state or {"config": run.config, "timesteps": 0, "snapshots": {}, "latest": None}
    state.setdefault("reached", {})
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


def save_snapshot(model: Any, run: SacRun, state: dict[str, Any], at: int) -> None:
    """Save the model as the level snapshot of step ``at`` and name it in ``state``."""
    _save_model(model, run.work / f"snapshot_{at}.zip")
    state["snapshots"][str(at)] = f"snapshot_{at}.zip"


def save_checkpoint(
    model: Any, run: SacRun, state: dict[str, Any], snapshot_at: int | None
) -> None:
    """Save the model (and the snapshot of budget ``snapshot_at``) and update ``state``."""
    t, work = model.num_timesteps, run.work
    if snapshot_at is not None:
        save_snapshot(model, run, state, snapshot_at)
    m_name, b_name = f"latest_{t}.zip", f"replay_buffer_{t}.pkl"
    _save_model(model, work / m_name)
    _save_model(model, work / b_name, buffer=True)
    state.update(timesteps=t, latest={"model": m_name, "buffer": b_name})
    atomic_json(work / "state.json", state)
    # Every other checkpoint goes: the previous one, and any a kill left behind (between
    # this write and the deletion, or mid-save), each up to a GB of replay buffer.
    for f in [*work.glob("latest_*.zip"), *work.glob("replay_buffer_*.pkl")]:
        if f.name not in (m_name, b_name):
            f.unlink(missing_ok=True)


def resolved_budgets(run: SacRun, state: dict[str, Any]) -> SacRun:
    """``run`` with each level's budget: as given, or the step its target was reached at."""
    if run.target_returns is None:
        return run
    return replace(run, budgets=[state["reached"][lv]["timesteps"] for lv in run.levels])
