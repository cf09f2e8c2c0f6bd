"""Snapshots of the batched engine: safetensors + npz + JSON, nothing unpickled.

Each seed's snapshot lives in its own run folder, so a seed can be resumed in any
process, beside any other seeds::

    seed<k>/snapshot/learner.safetensors  # its slice of every net, Adam's moments, torch RNG
    seed<k>/snapshot/state.json            # steps, episodes, updates, Adam's step, numpy RNG,
                                           # the buffer chunks that belong to this snapshot
    seed<k>/buffer/<from>-<to>.npz         # the transitions added between two snapshots

The buffer is written incrementally: a snapshot adds one chunk of what is new since the
last one, so a snapshot costs little and a killed run loses at most the steps since its
last snapshot. Chunks written after the newest complete snapshot (a run killed between
the two writes) are deleted when the run resumes.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from confounded_envs.benchmark.engines.batched.buffer import ReplayBuffer
from confounded_envs.benchmark.snapshots import find_snapshot, write_snapshot
from confounded_envs.errors import UserError

__all__ = [
    "StackedLearner", "BUFFER_DIR", "save_seed", "load_seed", "delete_buffer", "find_snapshot"
]  # fmt: skip

BUFFER_DIR = "buffer"
LEARNER_FILE, STATE_FILE = "learner.safetensors", "state.json"
_NETS = ("actor", "critic", "critic_target")


class StackedLearner(Protocol):
    """What a snapshot holds of a learner: three seed-stacked nets (every parameter has
    the seed on dimension 0), their two Adam optimizers, one torch stream a seed and the
    update count. The batched and the recurrent engines' learners both are one."""

    updates: int

    @property
    def actor(self) -> torch.nn.Module: ...
    @property
    def critic(self) -> torch.nn.Module: ...
    @property
    def critic_target(self) -> torch.nn.Module: ...
    @property
    def actor_opt(self) -> torch.optim.Optimizer: ...
    @property
    def critic_opt(self) -> torch.optim.Optimizer: ...
    @property
    def generators(self) -> list[torch.Generator]: ...


def _named(sac: StackedLearner) -> dict[str, torch.nn.Module]:
    return {"actor": sac.actor, "critic": sac.critic, "critic_target": sac.critic_target}


def _optimizers(sac: StackedLearner) -> dict[str, tuple[torch.optim.Optimizer, torch.nn.Module]]:
    return {"actor_opt": (sac.actor_opt, sac.actor), "critic_opt": (sac.critic_opt, sac.critic)}


def seed_tensors(sac: StackedLearner, i: int) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Seed ``i``'s slice of the learner: tensors, and the scalars that go in JSON."""
    tensors: dict[str, torch.Tensor] = {}
    for net_name, net in _named(sac).items():
        for name, p in net.named_parameters():
            tensors[f"{net_name}.{name}"] = p.detach()[i].cpu().contiguous()
    steps: dict[str, float] = {}
    for opt_name, (opt, net) in _optimizers(sac).items():
        for name, p in net.named_parameters():
            state = opt.state.get(p)
            if not state:  # before the first step of this optimizer
                continue
            for key in ("exp_avg", "exp_avg_sq"):
                tensors[f"{opt_name}.{name}.{key}"] = state[key][i].cpu().contiguous()
            steps[opt_name] = float(state["step"])
    tensors["torch_rng"] = sac.generators[i].get_state()
    return tensors, {"adam_steps": steps, "updates": sac.updates}


def load_seed_tensors(
    sac: StackedLearner, i: int, tensors: dict[str, torch.Tensor], scalars: dict[str, Any]
) -> None:
    """Put a seed's slice (from :func:`seed_tensors`) into slot ``i`` of ``sac``."""
    with torch.no_grad():
        for net_name, net in _named(sac).items():
            for name, p in net.named_parameters():
                p[i] = tensors[f"{net_name}.{name}"].to(p.device)
    for opt_name, (opt, net) in _optimizers(sac).items():
        if opt_name not in scalars["adam_steps"]:
            continue
        for name, p in net.named_parameters():
            state = opt.state[p]
            if not state:
                state["step"] = torch.tensor(scalars["adam_steps"][opt_name])
                state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
            for key in ("exp_avg", "exp_avg_sq"):
                state[key][i] = tensors[f"{opt_name}.{name}.{key}"].to(p.device)
    sac.generators[i].set_state(tensors["torch_rng"])
    sac.updates = int(scalars["updates"])


# -- the buffer's chunks ---------------------------------------------------------------
def _chunk_name(start: int, end: int) -> str:
    return f"{start:010d}-{end:010d}.npz"


def _write_chunk(directory: Path, buffer: ReplayBuffer, start: int) -> str:
    name = _chunk_name(start, buffer.added)
    tmp = directory / (name + ".tmp")
    with tmp.open("wb") as f:
        np.savez(f, **buffer.chunk(start))  # type: ignore[arg-type]
    os.replace(tmp, directory / name)
    return name


def _prune(chunks: list[str], added: int, capacity: int) -> list[str]:
    """The chunks still needed: those with a transition among the newest ``capacity``."""
    return [c for c in chunks if int(c.split("-")[1].split(".")[0]) > added - capacity]


def save_seed(
    run: Path, sac: StackedLearner, i: int, buffer: ReplayBuffer, state: dict[str, Any]
) -> None:
    """Snapshot seed ``i`` (slot ``i`` of ``sac``) into its run folder ``run``.

    ``state`` is the runner's part (``timesteps``, ``episodes``, ...); the buffer chunk
    of what is new goes first, then the snapshot that lists it, swapped in whole.
    """
    chunk_dir = run / BUFFER_DIR
    chunk_dir.mkdir(exist_ok=True)
    old = find_snapshot(run)
    chunks: list[str] = json.loads((old / STATE_FILE).read_text())["buffer_chunks"] if old else []
    start = int(chunks[-1].split("-")[1].split(".")[0]) if chunks else 0
    if buffer.added > start:
        chunks = [*chunks, _write_chunk(chunk_dir, buffer, start)]
    kept = _prune(chunks, buffer.added, buffer.capacity)
    tensors, scalars = seed_tensors(sac, i)
    full = {
        **state,
        **scalars,
        "numpy_rng": buffer.rng.bit_generator.state,
        "buffer_chunks": kept,
        "buffer_added": buffer.added,
    }

    def fill(tmp: Path) -> None:
        save_file(tensors, str(tmp / LEARNER_FILE))
        (tmp / STATE_FILE).write_text(json.dumps(full))

    write_snapshot(run, fill)
    for name in set(chunks) - set(kept):  # overwritten in the buffer: not needed any more
        (chunk_dir / name).unlink(missing_ok=True)


def load_seed(run: Path, sac: StackedLearner, i: int, buffer: ReplayBuffer) -> dict[str, Any]:
    """Restore seed ``i`` from its newest complete snapshot; returns the runner's state.

    Raises:
        UserError: the snapshot's buffer was deleted (a finished run without
            ``--keep-buffers``) or a chunk is missing.
    """
    snapshot = find_snapshot(run)
    if snapshot is None:
        raise FileNotFoundError(f"no snapshot in {run}")
    state = json.loads((snapshot / STATE_FILE).read_text())
    chunk_dir = run / BUFFER_DIR
    missing = [c for c in state["buffer_chunks"] if not (chunk_dir / c).is_file()]
    if missing:
        raise UserError(
            f"{run}: the replay buffer of this run is gone ({len(missing)} chunk(s) missing; a "
            "finished run deletes it unless --keep-buffers), so it cannot be extended as it "
            "was trained; use another --out to train a longer run from scratch"
        )
    for name in sorted(set(os.listdir(chunk_dir)) - set(state["buffer_chunks"])):
        (chunk_dir / name).unlink()  # written after the snapshot by a run that was killed
    chunks = state["buffer_chunks"]
    buffer.added = int(chunks[0].split("-")[0]) if chunks else 0  # older ones were pruned
    for name in chunks:
        with np.load(chunk_dir / name) as z:
            buffer.add_chunk({k: z[k] for k in buffer.fields})
    if buffer.added != state["buffer_added"]:
        raise UserError(f"{snapshot}: its buffer chunks do not add up; delete {run} to start over")
    buffer.rng.bit_generator.state = state["numpy_rng"]
    tensors = load_file(str(snapshot / LEARNER_FILE))
    load_seed_tensors(sac, i, tensors, state)
    return state


def delete_buffer(run: Path) -> None:
    """Drop a finished run's buffer chunks (the snapshot's weights stay)."""
    shutil.rmtree(run / BUFFER_DIR, ignore_errors=True)
