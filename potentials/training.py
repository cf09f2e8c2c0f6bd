"""The training loop shared by every method: epochs, snapshots, resume, logs.

A fit is one or more :class:`Phase` objects run by a :class:`Trainer` in a run
directory. After every epoch the trainer writes ``<phase>.pt`` (module and
optimiser states, the random generator, the history and the best states so
far) atomically, ``<phase>.csv`` (one row of losses per epoch) and ``cost.json``
(each phase's epochs, wall and CPU seconds of its epochs, summed over resumes; the
setup outside the epochs and a killed epoch's partial work are not counted; kept apart
from the history so that a resumed fit's history equals an uninterrupted one's). Started
again with the same config, a killed fit resumes after its last finished epoch
and ends with the same weights as an uninterrupted one: every random draw
comes from the trainer's generator, whose state is in the snapshot.

Snapshots hold tensors and plain Python values only and are read with
``torch.load(weights_only=True)``: no pickled objects.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import json
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from confounded_envs.errors import UserError
from confounded_envs.resume import MixedResumeError, changed_settings
from potentials.atomic import atomic_json, replaced_via
from potentials.diskfull import disk_full_is_user_error

__all__ = [
    "FitOutput",
    "Phase",
    "Trainer",
    "resolve_device",
    "ConfigMismatch",
    "minibatches",
    "torch_threads",
    "COST_FILE",
    "fit_cost",
]


COST_FILE = "cost.json"


def fit_cost(run_dir: str | Path) -> dict[str, Any] | None:
    """What the fit in ``run_dir`` cost, summed over its phases and resumes, or None.

    ``{"wall_s", "cpu_s", "cpu_hours", "phases": {...}}``; a total is None (unknown, not
    0) when a phase was resumed from a snapshot made before costs were kept.
    """
    path = Path(run_dir) / COST_FILE
    if not path.is_file():
        return None
    phases = json.loads(path.read_text())

    def total(key: str) -> float | None:
        values = [p[key] for p in phases.values()]
        return None if None in values else float(sum(values))

    wall, cpu = total("wall_s"), total("cpu_s")
    hours = None if cpu is None else cpu / 3600
    return {"wall_s": wall, "cpu_s": cpu, "cpu_hours": hours, "phases": phases}


class ConfigMismatch(MixedResumeError):
    """The run directory holds a fit made with another configuration."""


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run the block with ``torch.set_num_threads(n)``, then restore the caller's count.

    For library functions: a CLI ``main`` may set the count for its whole process, a
    function called from the user's code must not change it behind their back.
    """
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def resolve_device(device: str = "auto") -> torch.device:
    """``"auto"``: CUDA when present, else CPU; a UserError for a bad or absent device."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except RuntimeError:
        raise UserError(f"unknown device {device!r}; use auto, cpu or cuda.") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise UserError(f"device {device!r} asked for, but torch sees no CUDA device.")
    return dev


@dataclass
class FitOutput:
    """What a method's ``fit`` returns: the potential's tensors and how they combine.

    ``network`` is the checkpoint's network spec (see
    ``confounded_envs.potential.MLPPotential``); ``history`` the per-epoch
    losses of each phase; ``extras`` method-specific objects (not saved); ``records``
    JSON summaries the checkpoint keeps in its metadata's ``metrics`` (e.g. a causal
    fit's ``propensity``).
    """

    tensors: dict[str, Any]
    network: dict[str, Any]
    history: dict[str, list[dict[str, float]]]
    extras: dict[str, Any] = field(default_factory=dict)
    records: dict[str, Any] = field(default_factory=dict)


@dataclass
class Phase:
    """One stage of a fit.

    ``epoch_fn(epoch)`` trains one epoch and returns its mean losses;
    ``select`` maps a module name to the metric whose minimum picks the state
    kept for it (e.g. the behaviour policy by its validation loss); modules
    not in ``select`` keep their last state. ``stop(history)``, when given, ends the
    phase before ``epochs`` once it is true; it sees only the history, so a resumed
    phase stops where the uninterrupted one did.
    """

    name: str
    epochs: int
    modules: dict[str, nn.Module]
    optimizers: dict[str, torch.optim.Optimizer]
    epoch_fn: Callable[[int], dict[str, float]]
    select: dict[str, str] = field(default_factory=dict)
    stop: Callable[[list[dict[str, float]]], bool] | None = None


class Trainer:
    """Runs phases in ``run_dir`` with per-epoch snapshots and CSV logs."""

    def __init__(
        self,
        run_dir: str | Path,
        config: dict[str, Any],
        seed: int,
        progress: bool = True,
        data_fingerprint: str | None = None,
        extendable: tuple[str, ...] = (),
        defaults: dict[str, Any] | None = None,
    ):
        """``extendable``: config keys that may grow between runs (the last phase's epochs):
        rerunning with more epochs continues the fit; the result equals a fit run with
        that many epochs from the start (nothing depends on the total). ``defaults``: the
        config's defaults; a key a saved config lacks (a setting added since, whose
        default keeps the old behaviour) reads as its default."""
        self.extendable = extendable
        # compared with a JSON-decoded config.json, so in the same form (tuples as lists)
        self.defaults = json.loads(json.dumps(defaults or {}, default=str))
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.progress = progress
        self.cost: dict[str, dict[str, Any]] = {}  # phase -> epochs, wall_s, cpu_s
        self.generator = torch.Generator().manual_seed(seed)
        self._check_config(config)
        if data_fingerprint is not None:
            self._check_data(data_fingerprint)
        self._check_versions()

    @classmethod
    def for_fit(
        cls, run_dir: str | Path, cfg: Any, arrays: Any, progress: bool, extendable: str
    ) -> Trainer:
        """The trainer of one potential fit: its config dataclass is the run's config, its
        seed the generator's, and the data's fingerprint guards resumes; ``extendable``
        names the last phase's epoch count (what may grow between runs)."""
        return cls(
            run_dir,
            dataclasses.asdict(cfg),
            seed=cfg.seed,
            progress=progress,
            data_fingerprint=arrays.fingerprint(),
            extendable=(extendable,),
            # a key a saved config lacks reads as the value the fits before it used
            defaults={**dataclasses.asdict(type(cfg)()), **getattr(cfg, "BEFORE", {})},
        )

    def _check_data(self, fingerprint: str) -> None:
        """Snapshots of other data must not be resumed: the weights would be silently wrong."""
        path = self.run_dir / "data.sha256"
        if path.exists() and path.read_text().strip() != fingerprint:
            raise ConfigMismatch(
                f"{self.run_dir} holds a fit on other data (datasets, mask or their contents "
                "differ). Use another output directory, or delete it to start over."
            )
        with disk_full_is_user_error(path):
            path.write_text(fingerprint + "\n")

    def _check_versions(self) -> None:
        """A fit resumed under other library versions (a new machine's pip may pick a
        newer torch) would be half one's numbers and half the other's: refuse it."""
        from confounded_envs.provenance import library_versions, mixed_versions

        path, now = self.run_dir / "versions.json", library_versions()
        if path.exists():
            refusal = mixed_versions(self.run_dir, json.loads(path.read_text()), now, "fit", path)
            if refusal:
                raise ConfigMismatch(refusal)
        with disk_full_is_user_error(path):
            path.write_text(json.dumps(now, indent=2, sort_keys=True) + "\n")

    def _check_config(self, config: dict[str, Any]) -> None:
        path = self.run_dir / "config.json"
        text = json.dumps(config, indent=2, sort_keys=True, default=str)

        if path.exists():  # the shared rule (confounded_envs.resume); only epochs may grow
            saved, now = json.loads(path.read_text()), json.loads(text)
            changed = changed_settings(saved, now, self.extendable, self.defaults)
            if changed:
                raise ConfigMismatch(
                    f"{self.run_dir} holds a fit made with another configuration "
                    f"({', '.join(changed)} differ; {path}). Use another output directory, "
                    "or delete it to start over."
                )
        with disk_full_is_user_error(path):
            path.write_text(text + "\n")

    def run(self, phase: Phase) -> list[dict[str, float]]:
        """Train ``phase`` to its last epoch (resuming if a snapshot exists)."""
        snap = self.run_dir / f"{phase.name}.pt"
        history: list[dict[str, float]] = []
        best: dict[str, Any] = {}
        if snap.exists():
            history, best = self._load(snap, phase)
        cost = self.cost.setdefault(phase.name, {"epochs": 0, "wall_s": 0.0, "cpu_s": 0.0})
        if len(history) > phase.epochs:
            raise ConfigMismatch(
                f"{self.run_dir} already holds {len(history)} epochs of {phase.name}, more than "
                f"the {phase.epochs} asked; ask for at least {len(history)} or use another dir."
            )
        bar = _progress(phase, len(history), self.progress)
        for epoch in range(len(history), phase.epochs):
            if phase.stop is not None and phase.stop(history):
                break
            wall, cpu = time.perf_counter(), time.process_time()
            metrics = {"epoch": epoch, **phase.epoch_fn(epoch)}
            history.append(metrics)
            cost["epochs"] = len(history)
            if cost["wall_s"] is not None:  # None: resumed from a snapshot without costs
                cost["wall_s"] += time.perf_counter() - wall
                cost["cpu_s"] += time.process_time() - cpu
            for name, metric in phase.select.items():
                value = metrics[metric]
                # NaN never wins, and a NaN best (older snapshots) loses to anything.
                if value == value and (name not in best or not best[name]["value"] <= value):
                    state = copy.deepcopy(phase.modules[name].state_dict())
                    best[name] = {"value": metrics[metric], "epoch": epoch, "state": state}
            self._save(snap, phase, history, best)
            self._write_csv(phase.name, history)
            self._write_cost()
            if bar is not None:
                bar.update(1)
                bar.set_postfix({k: f"{v:.4g}" for k, v in metrics.items() if k != "epoch"})
        if bar is not None:
            bar.close()
        # also when no epoch ran (a rerun): a kill between the snapshot and the cost file
        # of the last epoch must not leave the cost one epoch short for good
        self._write_cost()
        for name, b in best.items():  # hand back the selected states
            phase.modules[name].load_state_dict(b["state"])
        return history

    def _save(self, snap: Path, phase: Phase, history, best) -> None:
        state = {
            "modules": {k: m.state_dict() for k, m in phase.modules.items()},
            "optimizers": {k: o.state_dict() for k, o in phase.optimizers.items()},
            "generator": self.generator.get_state(),
            "history": history,
            "best": best,
            "cost": self.cost[phase.name],
        }
        # atomic: a kill mid-write leaves the previous snapshot
        with replaced_via(snap, snap.with_suffix(".pt.tmp")) as tmp:
            torch.save(state, tmp)

    def _load(self, snap: Path, phase: Phase):
        state = torch.load(snap, weights_only=True)
        for k, m in phase.modules.items():
            m.load_state_dict(state["modules"][k])
        for k, o in phase.optimizers.items():
            o.load_state_dict(state["optimizers"][k])
        self.generator.set_state(state["generator"])
        # a snapshot from before costs were kept: its epochs' cost is unknown (not 0)
        unknown = {"epochs": len(state["history"]), "wall_s": None, "cpu_s": None}
        self.cost[phase.name] = dict(state.get("cost", unknown))
        return state["history"], state["best"]

    def _write_cost(self) -> None:
        # atomic: a kill mid-write must not leave a file that fails to parse on every rerun
        atomic_json(self.run_dir / COST_FILE, self.cost)

    def _write_csv(self, name: str, history: list[dict[str, float]]) -> None:
        keys = list(dict.fromkeys(k for row in history for k in row))
        path = self.run_dir / f"{name}.csv"
        with disk_full_is_user_error(path), open(path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=keys)
            w.writeheader()
            w.writerows(history)


def _progress(phase: Phase, done: int, enabled: bool):
    if not enabled:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=phase.epochs, initial=done, desc=phase.name, unit="epoch")


def minibatches(n: int, batch_size: int, generator: torch.Generator):
    """Shuffled index batches covering ``range(n)`` once (the last one may be short)."""
    perm = torch.randperm(n, generator=generator, device=generator.device)
    return list(perm.split(batch_size))
