"""Checkpoint files: a potential's weights (safetensors) and its metadata (JSON).

A checkpoint is two files side by side::

    <dir>/<env_id>/<method>.safetensors   # weights, numpy arrays by name
    <dir>/<env_id>/<method>.json          # metadata, see :class:`CheckpointMetadata`

Nothing here unpickles anything: weights are read with ``safetensors.numpy``
and metadata with ``json``. Loading checks the weights against the sha256
recorded in the metadata (and, when the caller knows them, the registry's
hashes and the expected observation size), so a corrupted or mismatched file
fails loudly instead of shaping rewards with the wrong network.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import MISSING, asdict, dataclass, field
from pathlib import Path
from typing import Any, TypedDict

import numpy as np

from confounded_envs.errors import UserError, is_int, is_number
from confounded_envs.ids import parse_confounded_id

__all__ = [
    "CheckpointError",
    "CheckpointMetadata",
    "Checkpoint",
    "RewardNormalisation",
    "checkpoint_paths",
    "save_checkpoint",
    "write_metadata",
    "load_checkpoint",
    "sha256_file",
    "validate_metadata",
]

FORMAT = "confounded-envs-potential/1"


class CheckpointError(UserError):
    """A checkpoint is missing, corrupted, or does not fit the environment."""


class _RewardMoments(TypedDict):
    mean: float
    std: float


class RewardNormalisation(_RewardMoments, total=False):
    """``(r - mean) / std``, the rewards' normalisation of the fit; ``kind`` names it
    (``"standardise"``, what ``potentials`` writes)."""

    kind: str


@dataclass
class CheckpointMetadata:
    """What a checkpoint needs to be applied exactly as it was trained.

    ``network`` describes how the tensors form the potential (see
    :class:`confounded_envs.potential.MLPPotential`); ``obs_mean``/``obs_std``
    are the normalisation the trainer applied to the masked observation.

    ``phi_mean`` (causal checkpoints) is the mean of the potential as the env applies
    it (the network's output, before beta) over the data named by ``phi_mean_data``:
    the constant of ``shaping="constant"``. Both are None in checkpoints made before
    they were recorded (``python -m potentials.phi_mean`` adds them).

    ``versions`` are the library versions the fit ran with
    (:func:`confounded_envs.provenance.library_versions`); empty in checkpoints made
    before they were recorded (the packaged ones until they are refitted).
    """

    method: str
    env_id: str
    base_id: str
    mask: list[int]
    obs_dim: int
    base_obs_dim: int
    network: dict[str, Any]
    obs_mean: list[float]
    obs_std: list[float]
    reward_normalisation: RewardNormalisation
    gamma: float
    datasets: list[str] = field(default_factory=list)
    hyperparameters: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    package_version: str = ""
    created: str = ""
    weights_sha256: str = ""
    format: str = FORMAT
    phi_mean: float | None = None
    phi_mean_data: str | None = None
    versions: dict[str, str] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, data: Any, source: str) -> CheckpointMetadata:
        """Build from a parsed JSON document, after :func:`validate_metadata`."""
        validate_metadata(data, source)
        known = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in data.items() if k in known})


def _required_fields() -> list[str]:
    fields = CheckpointMetadata.__dataclass_fields__
    return [k for k, f in fields.items() if f.default is MISSING and f.default_factory is MISSING]


def _check_vector(data: dict[str, Any], key: str, source: str, positive: bool) -> None:
    """``obs_mean``/``obs_std``: ``obs_dim`` finite numbers (and > 0 for a scale)."""
    v, n = data[key], data["obs_dim"]
    if not isinstance(v, list) or not all(is_number(x) for x in v):
        raise CheckpointError(f"{source}: field {key} must be a list of numbers, got {v!r:.80}.")
    if len(v) != n:
        raise CheckpointError(
            f"{source}: field {key} has {len(v)} entries but obs_dim is {n}; "
            "the metadata is inconsistent (re-fit or repair the file)."
        )
    bad = [i for i, x in enumerate(v) if not math.isfinite(x) or (positive and x <= 0)]
    if bad:
        need = "finite and > 0" if positive else "finite"
        why = (
            "a constant dim in the training data: re-fit with a floor on the std"
            if positive
            else "NaN or inf in the training data: clean the data and re-fit"
        )
        raise CheckpointError(
            f"{source}: field {key} must be {need}, but entries {bad[:10]} are "
            f"{[v[i] for i in bad[:10]]}; they would make every potential NaN or inf ({why})."
        )


def _check_mask(data: dict[str, Any], source: str) -> None:
    """The mask, the two sizes and the env ID must tell one story: a potential fitted on
    other hidden dims would load for an env of the same size and shape wrongly."""

    mask, obs_dim, base_dim = data["mask"], data["obs_dim"], data["base_obs_dim"]
    if len(set(mask)) != len(mask) or any(not 0 <= d < base_dim for d in mask):
        raise CheckpointError(
            f"{source}: field mask {mask} must list distinct dims in [0, base_obs_dim="
            f"{base_dim}); the metadata is inconsistent (re-fit or repair the file)."
        )
    if obs_dim + len(mask) != base_dim:
        raise CheckpointError(
            f"{source}: obs_dim {obs_dim} + {len(mask)} hidden dims != base_obs_dim "
            f"{base_dim}; the metadata is inconsistent (re-fit or repair the file)."
        )
    parsed = parse_confounded_id(data["env_id"])
    if parsed is not None and parsed != (data["base_id"], tuple(sorted(mask))):
        raise CheckpointError(
            f"{source}: env_id {data['env_id']} means base task {parsed[0]} with mask "
            f"{list(parsed[1])}, but the metadata says base_id {data['base_id']} and mask "
            f"{mask}; the metadata is inconsistent (re-fit or repair the file)."
        )


def _check_reward_normalisation(rn: Any, source: str) -> None:
    if not isinstance(rn, dict):
        raise CheckpointError(f"{source}: field reward_normalisation must be an object.")
    for k, x in rn.items():
        if isinstance(x, str):  # e.g. "kind": "standardise"
            continue
        if not is_number(x) or not math.isfinite(x) or (k in ("std", "scale") and x == 0):
            raise CheckpointError(
                f"{source}: field reward_normalisation.{k} is {x!r}; it must be a finite "
                "number (and non-zero for std/scale)."
            )


def validate_metadata(data: Any, source: str) -> None:
    """Check a checkpoint's metadata document (the one structure validator for it).

    Raises:
        CheckpointError: naming ``source`` and the first field that is wrong.
    """
    if not isinstance(data, dict):
        raise CheckpointError(
            f"{source}: checkpoint metadata must be a JSON object, got {type(data).__name__}."
        )
    missing = [k for k in _required_fields() if k not in data]
    if missing:
        raise CheckpointError(f"checkpoint metadata {source} lacks fields {missing}.")
    if data.get("format", FORMAT) != FORMAT:
        raise CheckpointError(
            f"checkpoint {source} has format {data.get('format')!r}; this version reads {FORMAT!r}."
        )
    for key in ("method", "env_id", "base_id"):
        if not isinstance(data[key], str):
            raise CheckpointError(f"{source}: field {key} must be a string, got {data[key]!r}.")
    for key in ("obs_dim", "base_obs_dim"):
        if not is_int(data[key]) or data[key] <= 0:
            raise CheckpointError(
                f"{source}: field {key} must be a positive integer, got {data[key]!r}."
            )
    if not isinstance(data["mask"], list) or not all(is_int(d) for d in data["mask"]):
        raise CheckpointError(f"{source}: field mask must be a list of integers.")
    _check_mask(data, source)
    net = data["network"]
    if not isinstance(net, dict) or not isinstance(net.get("heads"), list) or not net["heads"]:
        raise CheckpointError(
            f"{source}: field network must be an object with a non-empty 'heads' list."
        )
    _check_vector(data, "obs_mean", source, positive=False)
    _check_vector(data, "obs_std", source, positive=True)
    _check_reward_normalisation(data["reward_normalisation"], source)
    if not is_number(data["gamma"]) or not 0 <= data["gamma"] <= 1:
        raise CheckpointError(f"{source}: field gamma must be in [0, 1], got {data['gamma']!r}.")
    _check_phi_mean(data, source)
    v = data.get("versions", {})
    if not isinstance(v, dict) or not all(isinstance(x, str) for x in (*v, *v.values())):
        raise CheckpointError(
            f"{source}: field versions must map library names to version strings, got "
            f"{v!r:.80}; repair the file or refit."
        )


def _check_phi_mean(data: dict[str, Any], source: str) -> None:
    """``phi_mean`` absent/None or finite, with ``phi_mean_data`` naming its data."""
    phi, where = data.get("phi_mean"), data.get("phi_mean_data")
    if phi is None:
        return
    if not is_number(phi) or not math.isfinite(phi):
        raise CheckpointError(
            f"{source}: field phi_mean must be a finite number or null, got {phi!r}; "
            "recompute it with `python -m potentials.phi_mean`."
        )
    if not isinstance(where, str) or not where:
        raise CheckpointError(
            f"{source}: field phi_mean_data must name the data phi_mean was computed on; "
            "recompute it with `python -m potentials.phi_mean`."
        )


@dataclass
class Checkpoint:
    """Loaded weights plus metadata."""

    tensors: dict[str, np.ndarray]
    metadata: CheckpointMetadata
    path: Path
    # The weights' sha256 as loaded (and verified): the one record of which file shaped.
    sha256: str = ""


def checkpoint_paths(path: str | Path) -> tuple[Path, Path]:
    """(weights, metadata) paths for a checkpoint given either file or the stem."""
    p = Path(path)
    stem = p.with_suffix("") if p.suffix in {".safetensors", ".json"} else p
    return stem.with_suffix(".safetensors"), stem.with_suffix(".json")


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def save_checkpoint(
    path: str | Path, tensors: dict[str, np.ndarray], metadata: CheckpointMetadata
) -> tuple[Path, Path]:
    """Write ``<path>.safetensors`` and ``<path>.json``; returns both paths.

    The metadata records the weights' sha256, so a checkpoint found by path
    (not through a registry) is still verified on load. The metadata is validated
    first, so a checkpoint that loading would refuse is never written.
    """
    from safetensors.numpy import save_file

    weights, meta = checkpoint_paths(path)
    validate_metadata(asdict(metadata), str(meta))
    weights.parent.mkdir(parents=True, exist_ok=True)
    arrays = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in tensors.items()}
    save_file(arrays, str(weights))
    # safetensors creates the file owner-only (0600); give it the mode any other file
    # gets here, or an installed package's checkpoints are unreadable to other users.
    umask = os.umask(0)
    os.umask(umask)
    weights.chmod(0o666 & ~umask)
    metadata.weights_sha256 = sha256_file(weights)
    write_metadata(meta, metadata)
    return weights, meta


def write_metadata(path: str | Path, metadata: CheckpointMetadata) -> Path:
    """Validate ``metadata`` and write it as a checkpoint's JSON (the one writer of it).

    Alone, this changes a checkpoint's metadata without touching its weights (e.g. to
    add ``phi_mean``); the metadata's sha256 changes, so registry entries need updating.
    """
    meta = checkpoint_paths(path)[1]
    validate_metadata(asdict(metadata), str(meta))
    meta.write_text(json.dumps(asdict(metadata), indent=2, sort_keys=True) + "\n")
    return meta


def load_checkpoint(
    path: str | Path,
    *,
    sha256: str | None = None,
    metadata_sha256: str | None = None,
    obs_dim: int | None = None,
    env_id: str | None = None,
) -> Checkpoint:
    """Load and verify a checkpoint.

    Args:
        path: the ``.safetensors`` file, the ``.json`` file or their common stem.
        sha256: expected sha256 of the weights file (from a registry entry).
        metadata_sha256: expected sha256 of the metadata file (from a registry entry).
        obs_dim: the size of the (masked) observation the potential will see.
        env_id: the env the checkpoint is applied to, to catch a checkpoint of another mask.

    Raises:
        CheckpointError: naming the file and what does not match.
    """
    weights, meta = checkpoint_paths(path)
    for p in (weights, meta):
        if not p.is_file():
            raise CheckpointError(
                f"checkpoint file {p} does not exist; a checkpoint is a .safetensors file with a "
                ".json beside it, as written by `python -m potentials.fit --out DIR`."
            )
    actual = sha256_file(weights)
    if sha256 is not None and actual != sha256:
        raise CheckpointError(
            f"sha256 of {weights} is {actual} but the registry expects {sha256}: the file was "
            "changed or replaced. Re-download/re-fit it, or update the registry entry."
        )
    if metadata_sha256 is not None and (m := sha256_file(meta)) != metadata_sha256:
        raise CheckpointError(
            f"sha256 of {meta} is {m} but the registry expects {metadata_sha256}."
        )
    metadata = CheckpointMetadata.from_dict(_read_json(meta), str(meta))
    if metadata.weights_sha256 and metadata.weights_sha256 != actual:
        raise CheckpointError(
            f"{weights} does not match the weights_sha256 recorded in {meta}: the pair is "
            "inconsistent (one of them was replaced)."
        )
    if obs_dim is not None and metadata.obs_dim != obs_dim:
        raise CheckpointError(
            f"checkpoint {weights} expects {metadata.obs_dim}-dim observations but the env "
            f"gives {obs_dim}-dim ones (checkpoint made for {metadata.env_id}, mask "
            f"{metadata.mask}); fit one for this env with `python -m potentials.fit`."
        )
    if env_id is not None and metadata.env_id != env_id:
        # Same size but another env/mask: applying it would be silently wrong.
        raise CheckpointError(f"checkpoint {weights} was made for {metadata.env_id}, not {env_id}.")
    return Checkpoint(
        tensors=_read_weights(weights), metadata=metadata, path=weights, sha256=actual
    )


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise CheckpointError(
            f"{path} is not valid JSON (line {e.lineno}, column {e.colno}: {e.msg}); "
            "restore it or re-fit the checkpoint."
        ) from None


def _read_weights(path: Path) -> dict[str, np.ndarray]:
    from safetensors import SafetensorError
    from safetensors.numpy import load_file

    try:
        tensors = load_file(str(path))
    except SafetensorError as e:
        raise CheckpointError(
            f"{path} is not a readable safetensors file ({e}); restore it or re-fit it."
        ) from None
    for name, t in tensors.items():
        # A NaN weight would only surface as a NaN reward, steps later.
        if not np.isfinite(t).all():
            raise CheckpointError(f"{path}: tensor {name!r} holds NaN or inf values.")
    return tensors
