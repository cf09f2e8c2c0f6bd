"""``python -m potentials.phi_mean CHECKPOINT``: record a causal checkpoint's mean potential.

``phi_mean`` is the mean of the potential as the env applies it (the checkpoint's
network on the masked observation, in its own units, before beta) over the task's
committed sample (``tests/data/<task>_sample.npz`` of a source checkout) or, for a task
without one, over the checkpoint's fitting data (its metadata's ``datasets``). It is the
default ``c`` of ``gym.make(ID, shaping="constant")``; ``phi_mean_data`` names the data.

Only the checkpoint's JSON is rewritten (the weights stay), so the sha256 of the JSON
changes: ``--register FILE`` updates that registry's entry, as ``potentials.fit`` does.
``potentials.fit`` records ``phi_mean`` itself for new causal fits.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from confounded_envs.argparsing import DefaultsHelpFormatter, OneLineErrorParser, add_register_flag
from confounded_envs.checkpoints import (
    Checkpoint,
    CheckpointMetadata,
    load_checkpoint,
    write_metadata,
)
from confounded_envs.errors import UserError, run_cli
from confounded_envs.potential import MLPPotential
from potentials.evaluation_data import (  # ROOT, committed_sample, potential_values: re-exported
    ROOT,
    committed_sample,
    potential_values,
    sample_label,
    sample_obs,
)

__all__ = ["ROOT", "committed_sample", "potential_values", "phi_mean_of", "add_phi_mean", "main"]

PROG = "python -m potentials.phi_mean"


def phi_mean_of(ckpt: Checkpoint, transitions=None) -> tuple[float, str]:
    """(``phi_mean``, ``phi_mean_data``) of ``ckpt``.

    On the task's committed sample when there is one; else on ``transitions`` (the
    fitting data, already masked) or, when not given, the checkpoint's own datasets.
    """
    meta = ckpt.metadata
    sample = committed_sample(meta.base_id, meta.datasets)
    if sample is not None:
        obs, label = sample_obs(meta, sample), sample_label(sample)
    else:
        if transitions is None:
            from potentials.transitions import load_transitions

            transitions = load_transitions(meta.datasets, meta.env_id)
        obs = transitions.obs
        label = "fitting data: " + ", ".join(transitions.dataset_ids)
    phi = potential_values(MLPPotential(ckpt), obs)
    if not len(phi) or not np.isfinite(phi).all():
        raise UserError(f"{ckpt.path}: the potential is empty or not finite on {label}.")
    return float(phi.mean()), label


def add_phi_mean(path: str | Path) -> CheckpointMetadata:
    """Compute ``phi_mean`` of the checkpoint at ``path`` and write it into its JSON."""
    ckpt = load_checkpoint(path)
    meta = ckpt.metadata
    meta.phi_mean, meta.phi_mean_data = phi_mean_of(ckpt)
    write_metadata(ckpt.path, meta)
    return meta


def build_parser() -> argparse.ArgumentParser:
    """The CLI's parser."""
    p = OneLineErrorParser(
        prog=PROG, description=__doc__.splitlines()[0], formatter_class=DefaultsHelpFormatter
    )
    p.add_argument("checkpoint", type=Path, help="the .safetensors file (or its .json)")
    add_register_flag(p, "update the checkpoint's entry in")
    return p


def _main(argv: Sequence[str] | None) -> int:
    from confounded_envs.checkpoints import checkpoint_paths, sha256_file
    from confounded_envs.registry import add_checkpoint_entry, user_registry_path

    args = build_parser().parse_args(argv)
    meta = add_phi_mean(args.checkpoint)
    weights, json_path = checkpoint_paths(args.checkpoint)
    print(f"{meta.env_id} {meta.method}: phi_mean {meta.phi_mean:.6g} on {meta.phi_mean_data}")
    if args.register:
        reg = user_registry_path() if args.register == "user" else Path(args.register)
        add_checkpoint_entry(reg, meta.env_id, meta.method, weights)
        print(f"updated its entry in {reg}")
    else:
        print(f"wrote {json_path}; a registry listing it needs metadata_sha256 "
              f"{sha256_file(json_path)} (or rerun with --register REGISTRY)")  # fmt: skip
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI: a user mistake is one ``error:`` line and exit 2."""
    return run_cli(lambda: _main(argv), PROG, resumable=False)


if __name__ == "__main__":
    sys.exit(main())
