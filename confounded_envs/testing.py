"""Testing helpers: random-weight potential checkpoints, in the real checkpoint format,
and the record of a benchmark run folder that a bit-identical rerun must match.

For tests (ours and users') that need a checkpoint without training one, or that check
that a resumed (or differently grouped) run equals an uninterrupted one.

Example:
    >>> from confounded_envs.testing import write_random_checkpoint
    >>> ckpt_dir = tmp_path / "ConfoundedHopper-v5-mask2"  # doctest: +SKIP
    >>> weights = write_random_checkpoint(ckpt_dir / "causal")  # doctest: +SKIP
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from confounded_envs.checkpoints import CheckpointMetadata, save_checkpoint
from confounded_envs.errors import UserError
from confounded_envs.ids import parse_confounded_id

__all__ = ["random_mlp", "write_random_checkpoint", "run_record", "assert_same_run"]


def random_mlp(rng: np.random.Generator, prefix: str, sizes: list[int]) -> dict[str, np.ndarray]:
    """Tensors ``{prefix}.{i}.weight|bias`` of a random MLP with layer ``sizes``."""
    t = {}
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        t[f"{prefix}.{i}.weight"] = rng.normal(0, 1 / np.sqrt(a), (b, a)).astype(np.float32)
        t[f"{prefix}.{i}.bias"] = rng.normal(0, 0.1, b).astype(np.float32)
    return t


def write_random_checkpoint(
    path: str | Path,
    env_id: str = "ConfoundedHopper-v5-mask2",
    obs_dim: int = 10,
    method: str = "causal",
    heads: int = 2,
    actor_dim: int | None = None,
    seed: int = 0,
    hidden: tuple[int, ...] = (16, 16),
    datasets: list[str] | None = None,
) -> Path:
    """Write a random-weight potential with full metadata; returns the weights path.

    ``actor_dim`` makes a CQL-style actor-critic potential ``E_x Q(s, x)``; ``datasets``
    names the data it was "fitted" on (none by default).
    """
    rng = np.random.default_rng(seed)
    tensors, names = {}, [f"v{i}" for i in range(heads)]
    in_dim = obs_dim + (actor_dim or 0)
    for n in names:
        tensors.update(random_mlp(rng, n, [in_dim, *hidden, 1]))
    network: dict = {"heads": names, "reduce": "min" if heads > 1 else "mean"}
    if actor_dim:
        tensors.update(random_mlp(rng, "actor", [obs_dim, *hidden, 2 * actor_dim]))
        tensors["action_noise"] = rng.standard_normal((5, actor_dim)).astype(np.float32)
        network.update(actor="actor", action_noise="action_noise")
    parsed = parse_confounded_id(env_id)
    if parsed is None:
        raise UserError(f"{env_id!r} is not a confounded ID such as 'ConfoundedHopper-v5-mask2'.")
    base_id, mask = parsed[0], list(parsed[1])
    meta = CheckpointMetadata(
        method=method,
        env_id=env_id,
        base_id=base_id,
        mask=mask,
        obs_dim=obs_dim,
        base_obs_dim=obs_dim + len(mask),
        network=network,
        obs_mean=rng.normal(0, 0.1, obs_dim).tolist(),
        obs_std=(1 + rng.random(obs_dim)).tolist(),
        reward_normalisation={"mean": 0.0, "std": 1.0},
        gamma=0.99,
        hyperparameters={"random": True},
        created="test",
        datasets=list(datasets or []),
    )
    weights, _ = save_checkpoint(path, tensors, meta)
    return weights


def run_record(run: str | Path) -> dict[str, object]:
    """What a batched or recurrent run folder holds that a bit-identical rerun must match:
    ``eval.csv`` and ``train.csv``, the newest snapshot's tensors (weights, Adam's moments,
    the torch stream) and its state (steps, episodes, the numpy stream; not the names of
    the buffer's chunks, which depend on when snapshots were taken)."""
    import json

    from safetensors.torch import load_file

    d = Path(run)
    out: dict[str, object] = {n: (d / n).read_text() for n in ("eval.csv", "train.csv")}
    out.update(load_file(str(d / "snapshot" / "learner.safetensors")))
    state = json.loads((d / "snapshot" / "state.json").read_text())
    out["state"] = {k: v for k, v in state.items() if k != "buffer_chunks"}
    return out


def assert_same_run(a: dict[str, object], b: dict[str, object]) -> None:
    """Two :func:`run_record` s are equal, tensors bit for bit.

    Raises:
        AssertionError: naming the first entry that differs.
    """
    import torch

    assert a.keys() == b.keys(), sorted(set(a) ^ set(b))
    for k in a:
        x, y = a[k], b[k]
        same = torch.equal(x, y) if isinstance(x, torch.Tensor) else x == y  # type: ignore[arg-type]
        assert same, f"{k} differs"
