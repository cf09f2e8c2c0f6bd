"""The checkpoint registry: what ``registry.yaml`` says exists, and where potentials live.

``registry.yaml`` (shipped inside the package) lists the base tasks, their
masks and PBRS scales, and the pretrained potential per env ID and method.
Users add their own potentials without editing the package, in order of
precedence:

1. ``gym.make(ID, shaping=PATH)``: a checkpoint file;
2. ``gym.make(ID, shaping="causal", registry=FILE)`` or ``checkpoint_dir=DIR``;
3. the environment variables ``CONFOUNDED_ENVS_REGISTRY`` (registry files,
   ``os.pathsep``-separated) and ``CONFOUNDED_ENVS_CHECKPOINTS`` (directories
   laid out as ``DIR/<env_id>/<method>.safetensors``, what ``potentials.fit --out`` writes);
4. the user registry ``$XDG_CONFIG_HOME/confounded-envs/registry.yaml`` (default
   ``~/.config/...``), which ``potentials.fit --register`` writes;
5. the package's own ``registry.yaml``.
"""

from __future__ import annotations

import functools
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import yaml

from confounded_envs.checkpoints import checkpoint_paths, sha256_file
from confounded_envs.masks import mask_from_suffix, mask_to_suffix

__all__ = [
    "SHAPING_METHODS",
    "PACKAGE_DIR",
    "REGISTRY_ENV_VAR",
    "CHECKPOINTS_ENV_VAR",
    "TaskEntry",
    "CheckpointEntry",
    "CheckpointNotFoundError",
    "Registry",
    "load_registry",
    "package_registry",
    "confounded_id",
    "parse_confounded_id",
    "find_checkpoint",
    "add_checkpoint_entry",
    "fit_command",
    "user_registry_path",
]

SHAPING_METHODS = ("causal", "cql", "trex")
PACKAGE_DIR = Path(__file__).resolve().parent
REGISTRY_ENV_VAR = "CONFOUNDED_ENVS_REGISTRY"
CHECKPOINTS_ENV_VAR = "CONFOUNDED_ENVS_CHECKPOINTS"


def user_registry_path() -> Path:
    """The per-user registry that ``potentials.fit --register`` writes by default."""
    base = os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config"
    return Path(base) / "confounded-envs" / "registry.yaml"


class CheckpointNotFoundError(FileNotFoundError, ValueError):
    """No potential for (env ID, method) where the caller said to look."""


def confounded_id(base_id: str, mask: tuple[int, ...] | list[int]) -> str:
    """``("Hopper-v5", (5, 6))`` -> ``"ConfoundedHopper-v5-mask5_6"``."""
    return f"Confounded{base_id}-mask{mask_to_suffix(mask)}"


_CONFOUNDED_ID = re.compile(r"^Confounded(?P<base>.+)-mask(?P<suffix>[0-9_]+)$")


def parse_confounded_id(env_id: str) -> tuple[str, tuple[int, ...]] | None:
    """The inverse of :func:`confounded_id`: ``(base ID, mask)``, or None for other IDs.

    A registered ID answers from its spec (the kwargs ``gym.make`` will use), so an ID
    registered under a custom name still parses; otherwise the name is read.

    Example:
        >>> parse_confounded_id("ConfoundedHopper-v5-mask5_6")
        ('Hopper-v5', (5, 6))
        >>> parse_confounded_id("Hopper-v5") is None
        True
    """
    spec = gym.registry.get(env_id)
    kwargs = (spec.kwargs or {}) if spec is not None else {}
    if "base_id" in kwargs and "mask" in kwargs:
        return str(kwargs["base_id"]), tuple(int(i) for i in kwargs["mask"])
    m = _CONFOUNDED_ID.match(env_id)
    return (m.group("base"), mask_from_suffix(m.group("suffix"))) if m else None


@dataclass(frozen=True)
class TaskEntry:
    """A base task as the registry describes it."""

    base_id: str
    name: str
    obs_dim: int
    max_episode_steps: int
    beta: dict[str, float]
    masks: dict[tuple[int, ...], str]
    requires: str | None = None


@dataclass(frozen=True)
class CheckpointEntry:
    """Where the potential of (env ID, method) lives and the hashes it must have."""

    env_id: str
    method: str
    path: Path
    sha256: str | None = None
    metadata_sha256: str | None = None


@dataclass(frozen=True)
class Registry:
    tasks: dict[str, TaskEntry]
    checkpoints: dict[tuple[str, str], CheckpointEntry]
    source: Path

    def task(self, base_id: str) -> TaskEntry | None:
        return self.tasks.get(base_id)


def _parse(data: dict[str, Any], source: Path) -> Registry:
    tasks = {}
    for base_id, t in (data.get("tasks") or {}).items():
        masks = {mask_from_suffix(str(k)): str(v) for k, v in (t.get("masks") or {}).items()}
        tasks[base_id] = TaskEntry(
            base_id=base_id,
            name=t.get("name", base_id.split("-")[0].lower()),
            obs_dim=int(t["obs_dim"]),
            max_episode_steps=int(t["max_episode_steps"]),
            beta={k: float(v) for k, v in (t.get("beta") or {}).items()},
            masks=masks,
            requires=t.get("requires"),
        )
    ckpts = {}
    for env_id, methods in (data.get("checkpoints") or {}).items():
        for method, e in (methods or {}).items():
            path = Path(e["path"])
            # Relative paths are relative to the registry file's directory (for the
            # package registry that is the package itself).
            path = path if path.is_absolute() else source.parent / path
            ckpts[(env_id, method)] = CheckpointEntry(
                env_id, method, path, e.get("sha256"), e.get("metadata_sha256")
            )
    return Registry(tasks=tasks, checkpoints=ckpts, source=source)


def load_registry(path: str | Path) -> Registry:
    """Read a registry file (the package's or a user's)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(
            f"registry file {p} does not exist (set by argument or ${REGISTRY_ENV_VAR})."
        )
    # absolute(), not resolve(): in a source checkout the package's registry.yaml is a
    # symlink to the top-level file, and its relative paths are relative to the package.
    return _parse(yaml.safe_load(p.read_text()) or {}, p.absolute())


@functools.cache
def package_registry() -> Registry:
    """The registry shipped with the package (``confounded_envs/registry.yaml``)."""
    return load_registry(PACKAGE_DIR / "registry.yaml")


def _env_paths(var: str) -> list[str]:
    return [p for p in os.environ.get(var, "").split(os.pathsep) if p]


def _from_dir(directory: str | Path, env_id: str, method: str) -> CheckpointEntry | None:
    weights, meta = checkpoint_paths(Path(directory) / env_id / method)
    return (
        CheckpointEntry(env_id, method, weights) if weights.is_file() and meta.is_file() else None
    )


def find_checkpoint(
    env_id: str,
    method: str,
    registry: str | Path | None = None,
    checkpoint_dir: str | Path | None = None,
) -> CheckpointEntry | None:
    """The checkpoint for (env ID, method), by the precedence in the module docstring."""
    registries = ([registry] if registry else []) + _env_paths(REGISTRY_ENV_VAR)
    directories = ([checkpoint_dir] if checkpoint_dir else []) + _env_paths(CHECKPOINTS_ENV_VAR)
    # Explicit arguments first, then environment variables, then the package.
    order: list[tuple[str, Any]] = []
    if registry:
        order.append(("registry", registries.pop(0)))
    if checkpoint_dir:
        order.append(("dir", directories.pop(0)))
    order += [("registry", r) for r in registries] + [("dir", d) for d in directories]
    if user_registry_path().is_file():
        order.append(("registry", user_registry_path()))
    n_explicit = bool(registry) + bool(checkpoint_dir)
    for i, (kind, src) in enumerate(order):
        entry = (
            load_registry(src).checkpoints.get((env_id, method))
            if kind == "registry"
            else _from_dir(src, env_id, method)
        )
        if entry is not None:
            return entry
        if i == n_explicit - 1:
            # A source the caller named must have it: falling through to other
            # potentials would shape with one they did not ask for.
            raise CheckpointNotFoundError(
                f"no {method!r} potential for {env_id} in "
                + " or ".join(f"{k} {s}" for k, s in order[:n_explicit])
                + f" (a directory must hold {env_id}/{method}.safetensors and .json)."
            )
    return package_registry().checkpoints.get((env_id, method))


def fit_command(env_id: str, method: str, task: TaskEntry | None) -> str:
    """The ``potentials.fit`` command that would make the missing checkpoint."""
    name = task.name if task else "<task>"
    if task and task.requires:  # Adroit: the D4RL data (SAC cannot make it from scratch)
        ds = " ".join(f"--dataset D4RL/{name}/{lv}-v2" for lv in ("human", "cloned", "expert"))
    else:
        levels = ("simple", "medium", "expert")
        ds = " ".join(f"--dataset confounded/{name}/{lv}-v0" for lv in levels)
    return (
        f"python -m potentials.fit --env {env_id} --method {method} {ds} "
        "--out checkpoints --register"
    )


def add_checkpoint_entry(
    registry_path: str | Path, env_id: str, method: str, weights: str | Path
) -> dict[str, str]:
    """Add or replace (env ID, method) in a user registry file; returns the entry written.

    The path is stored relative to the registry file when it lies below it.
    """
    reg = Path(registry_path)
    data = yaml.safe_load(reg.read_text()) if reg.is_file() else None
    data = data or {"version": 1, "checkpoints": {}}
    weights_p, meta_p = checkpoint_paths(Path(weights).resolve())
    try:
        rel = str(weights_p.relative_to(reg.absolute().parent))
    except ValueError:
        rel = str(weights_p)
    entry = {"path": rel, "sha256": sha256_file(weights_p), "metadata_sha256": sha256_file(meta_p)}
    data.setdefault("checkpoints", {}).setdefault(env_id, {})[method] = entry
    reg.parent.mkdir(parents=True, exist_ok=True)
    reg.write_text(yaml.safe_dump(data, sort_keys=True))
    return entry
