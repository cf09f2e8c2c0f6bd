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

A source named by argument (2) must hold the potential, or ``gym.make`` fails
(:class:`CheckpointNotFoundError`); among 3-5 the first that holds it wins. A
directory in ``CONFOUNDED_ENVS_CHECKPOINTS`` that does not exist is warned about;
a file in ``CONFOUNDED_ENVS_REGISTRY`` that does not exist is an error.

User registries list **checkpoints only**. Tasks, masks and default betas are the
package's: register another mask with :func:`confounded_envs.register_confounded`
and pass ``beta=`` to ``gym.make``. A user registry with a ``tasks:`` section is
refused (:class:`RegistryError`) rather than read and silently ignored.

A registry file is YAML of this shape (``path`` relative to the file)::

    version: 1
    checkpoints:
      ConfoundedHopper-v5-mask2:
        causal: {path: ..., sha256: ..., metadata_sha256: ...}
"""

from __future__ import annotations

import functools
import math
import os
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from confounded_envs.checkpoints import checkpoint_paths, sha256_file
from confounded_envs.errors import UserError, is_int, is_number
from confounded_envs.masks import mask_from_suffix

__all__ = [
    "SHAPING_METHODS",
    "FITTED_METHODS",
    "CONSTANT",
    "CONSTANT_SOURCE",
    "PACKAGE_DIR",
    "REGISTRY_ENV_VAR",
    "CHECKPOINTS_ENV_VAR",
    "TaskEntry",
    "DatasetRecipe",
    "CheckpointEntry",
    "CheckpointNotFoundError",
    "RegistryError",
    "RegistryNotFoundError",
    "Registry",
    "load_registry",
    "package_registry",
    "find_checkpoint",
    "add_checkpoint_entry",
    "fit_command",
    "user_registry_path",
]

# The potentials potentials.fit makes, each a checkpoint per env ID.
FITTED_METHODS = ("causal", "cql", "trex")
# phi = c, never fitted: c is the phi_mean of the CONSTANT_SOURCE checkpoint, whose beta
# it also takes (c is in that potential's units).
CONSTANT = "constant"
CONSTANT_SOURCE = "causal"
# Every method name gym.make(ID, shaping=...) accepts.
SHAPING_METHODS = (*FITTED_METHODS, CONSTANT)
PACKAGE_DIR = Path(__file__).resolve().parent
REGISTRY_ENV_VAR = "CONFOUNDED_ENVS_REGISTRY"
CHECKPOINTS_ENV_VAR = "CONFOUNDED_ENVS_CHECKPOINTS"


def user_registry_path() -> Path:
    """The per-user registry that ``potentials.fit --register`` writes by default."""
    base = os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config"
    return Path(base) / "confounded-envs" / "registry.yaml"


class CheckpointNotFoundError(FileNotFoundError, UserError):
    """No potential for (env ID, method) where the caller said to look."""


class RegistryError(UserError):
    """A registry file is missing, not YAML, or not of the registry's shape."""


class RegistryNotFoundError(FileNotFoundError, RegistryError):
    """A registry file that was named (argument or environment variable) does not exist."""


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
    ref_scores: dict[str, RefScore] = field(default_factory=dict)
    """reference returns by policy (:data:`REF_POLICIES`), for normalised scores"""
    datasets: DatasetRecipe | None = None
    """how ``potentials.collect`` makes the task's current offline datasets"""


@dataclass(frozen=True)
class DatasetRecipe:
    """The current version of a task's SAC level datasets and how they are made.

    Each level is the behaviour SAC's snapshot at the first episode end where its
    recent mean training return reaches the level's target; ``steps`` caps training.
    ``python -m potentials.collect --task T`` follows it and writes
    ``confounded/<name>/<level>-v<version>``.
    """

    version: int
    target_returns: dict[str, float]
    """level -> target return, increasing in the order given"""
    steps: int


REF_POLICIES = ("random", "sac")
"""``random``: a uniform random policy; ``sac``: full-state SAC at the evidence plan's budget."""


@dataclass(frozen=True)
class RefScore:
    """A reference return of a base task and how it was measured."""

    score: float
    command: str
    date: str
    budget: str = ""
    """what it cost: episodes for a random policy; steps and seeds for SAC"""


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


def _fail(source: Path, where: str, problem: str) -> RegistryError:
    return RegistryError(f"registry {source}: {where} {problem}")


def _mapping(value: Any, source: Path, where: str) -> dict[str, Any]:
    """``value`` if it is a mapping (an absent section is an empty one)."""
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise _fail(source, where, f"must be a mapping (key: value), got {value!r:.60}.")
    return value


def _number(value: Any, source: Path, where: str, kind: type) -> Any:
    if not (is_number(value) if kind is float else is_int(value)):
        raise _fail(source, where, f"must be {'a number' if kind is float else 'an integer'}.")
    return kind(value)


def _mask_key(key: Any, source: Path, where: str) -> tuple[int, ...]:
    try:
        return mask_from_suffix(str(key))
    except ValueError as e:
        raise _fail(source, f"{where}.{key}", f"is not a mask: {e}") from None


def _parse_task(base_id: str, t: Any, source: Path) -> TaskEntry:
    where = f"tasks.{base_id}"
    t = _mapping(t, source, where)
    for key in ("obs_dim", "max_episode_steps"):
        if key not in t:
            raise _fail(source, where, f"lacks '{key}:'.")
    masks = _mapping(t.get("masks"), source, f"{where}.masks")
    betas = _mapping(t.get("beta"), source, f"{where}.beta")
    return TaskEntry(
        base_id=base_id,
        name=str(t.get("name", base_id.split("-")[0].lower())),
        obs_dim=_number(t["obs_dim"], source, f"{where}.obs_dim", int),
        max_episode_steps=_number(
            t["max_episode_steps"], source, f"{where}.max_episode_steps", int
        ),
        beta={k: _number(v, source, f"{where}.beta.{k}", float) for k, v in betas.items()},
        masks={_mask_key(k, source, f"{where}.masks"): str(v) for k, v in masks.items()},
        requires=None if t.get("requires") is None else str(t["requires"]),
        ref_scores=_parse_refs(t.get("ref_scores"), source, f"{where}.ref_scores"),
        datasets=_parse_recipe(t.get("datasets"), source, f"{where}.datasets"),
    )


def _parse_recipe(r: Any, source: Path, where: str) -> DatasetRecipe | None:
    if r is None:
        return None
    r = _mapping(r, source, where)
    for key in ("version", "target_returns", "steps"):
        if key not in r:
            raise _fail(source, where, f"lacks '{key}:'.")
    targets = _mapping(r["target_returns"], source, f"{where}.target_returns")
    values = [_number(v, source, f"{where}.target_returns.{k}", float) for k, v in targets.items()]
    if not values or any(b <= a for a, b in zip(values, values[1:], strict=False)):
        raise _fail(source, f"{where}.target_returns", "must increase level by level.")
    version, steps = (_number(r[k], source, f"{where}.{k}", int) for k in ("version", "steps"))
    if version < 0 or steps <= 0:
        raise _fail(source, where, "needs version >= 0 and steps > 0.")
    return DatasetRecipe(version, dict(zip(map(str, targets), values, strict=True)), steps)


def _parse_refs(refs: Any, source: Path, where: str) -> dict[str, RefScore]:
    if refs is None:
        return {}
    out = {}
    for policy, r in _mapping(refs, source, where).items():
        at = f"{where}.{policy}"
        if policy not in REF_POLICIES:
            raise _fail(source, at, f"is not a reference policy; use one of {REF_POLICIES}.")
        r = _mapping(r, source, at)
        for key in ("score", "command", "date"):
            if key not in r:
                raise _fail(source, at, f"lacks '{key}:'.")
        score = _number(r["score"], source, f"{at}.score", float)
        if not math.isfinite(score):
            raise _fail(source, f"{at}.score", "must be finite.")
        out[str(policy)] = RefScore(score, str(r["command"]), str(r["date"]),
                                    str(r.get("budget", "")))  # fmt: skip
    return out


def _parse_entry(env_id: str, method: str, e: Any, source: Path) -> CheckpointEntry:
    where = f"checkpoints.{env_id}.{method}"
    if not isinstance(e, dict):
        raise _fail(
            source, where, f"must be a mapping with 'path:' (and 'sha256:'), got {e!r:.60}."
        )
    if not isinstance(e.get("path"), str) or not e["path"]:
        raise _fail(
            source, where, "lacks 'path:' (the .safetensors file, relative to the registry)."
        )
    for key in ("sha256", "metadata_sha256"):
        if e.get(key) is not None and not isinstance(e[key], str):
            raise _fail(source, f"{where}.{key}", "must be a hex string.")
    path = Path(e["path"])
    # Relative paths are relative to the registry file's directory (for the
    # package registry that is the package itself).
    path = path if path.is_absolute() else source.parent / path
    return CheckpointEntry(env_id, method, path, e.get("sha256"), e.get("metadata_sha256"))


def _parse(data: Any, source: Path) -> Registry:
    """Validate a registry document's structure and build it (the one validator)."""
    data = _mapping(data, source, "the top level")
    tasks = {
        str(b): _parse_task(str(b), t, source)
        for b, t in _mapping(data.get("tasks"), source, "tasks").items()
    }
    ckpts = {}
    for env_id, methods in _mapping(data.get("checkpoints"), source, "checkpoints").items():
        for method, e in _mapping(methods, source, f"checkpoints.{env_id}").items():
            ckpts[(str(env_id), str(method))] = _parse_entry(str(env_id), str(method), e, source)
    return Registry(tasks=tasks, checkpoints=ckpts, source=source)


def _read_yaml(path: Path) -> Any:
    try:
        return yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(e, "problem", None) or str(e)
        raise RegistryError(f"registry {path} is not valid YAML{at}: {problem}.") from None


def load_registry(path: str | Path) -> Registry:
    """Read and validate a registry file (the package's or a user's).

    Raises:
        RegistryError: the file is missing, is not YAML, or is not of the registry's
            shape; the message names the file and the entry.
    """
    p = Path(path)
    if not p.is_file():
        raise RegistryNotFoundError(f"registry file {p} does not exist.")
    # absolute(), not resolve(): in a source checkout the package's registry.yaml is a
    # symlink to the top-level file, and its relative paths are relative to the package.
    return _parse(_read_yaml(p), p.absolute())


@functools.cache
def package_registry() -> Registry:
    """The registry shipped with the package (``confounded_envs/registry.yaml``)."""
    return load_registry(PACKAGE_DIR / "registry.yaml")


def _user_registry(path: str | Path) -> Registry:
    """A registry other than the package's: checkpoints only (see the module docstring)."""
    reg = load_registry(path)
    if reg.tasks and reg.source.resolve() != package_registry().source.resolve():
        raise RegistryError(
            f"registry {reg.source} has a 'tasks:' section, but user registries list "
            "checkpoints only: register a mask with confounded_envs.register_confounded(base_id, "
            "mask) and pass beta= to gym.make."
        )
    return reg


def _env_paths(var: str) -> list[str]:
    return [p for p in os.environ.get(var, "").split(os.pathsep) if p]


def _from_dir(directory: str | Path, env_id: str, method: str) -> CheckpointEntry | None:
    weights, meta = checkpoint_paths(Path(directory) / env_id / method)
    return (
        CheckpointEntry(env_id, method, weights) if weights.is_file() and meta.is_file() else None
    )


@dataclass(frozen=True)
class _Source:
    """A place a potential may be: a registry file or a checkpoint directory."""

    kind: str  # "registry" | "dir"
    path: str | Path
    origin: str  # how the user gave it, for messages: "registry=", "$CONFOUNDED_ENVS_REGISTRY"

    def lookup(self, env_id: str, method: str) -> CheckpointEntry | None:
        if self.kind == "dir":
            return _from_dir(self.path, env_id, method)
        if not Path(self.path).is_file():
            raise RegistryNotFoundError(
                f"{self.origin} names the registry file {self.path}, which does not exist; "
                "fix the path (or unset it)."
            )
        return _user_registry(self.path).checkpoints.get((env_id, method))

    def __str__(self) -> str:
        missing = self.kind == "dir" and not Path(self.path).is_dir()
        return f"{self.kind} {self.path}" + (" (which does not exist)" if missing else "")


def _first_found(sources: list[_Source], env_id: str, method: str) -> CheckpointEntry | None:
    return next((e for s in sources if (e := s.lookup(env_id, method)) is not None), None)


def _env_dirs() -> Iterator[_Source]:
    """The directories of ``$CONFOUNDED_ENVS_CHECKPOINTS``, warning about missing ones."""
    for d in _env_paths(CHECKPOINTS_ENV_VAR):
        if not Path(d).is_dir():
            # Why a warning: falling back to the packaged potential is what the user
            # gets, but they set the variable expecting their own.
            warnings.warn(
                f"${CHECKPOINTS_ENV_VAR} lists {d}, which is not a directory; it is skipped "
                "(the next source, e.g. the packaged potential, is used). Fix or unset it.",
                UserWarning,
                stacklevel=3,
            )
            continue
        yield _Source("dir", d, f"${CHECKPOINTS_ENV_VAR}")


def find_checkpoint(
    env_id: str,
    method: str,
    registry: str | Path | None = None,
    checkpoint_dir: str | Path | None = None,
) -> CheckpointEntry | None:
    """The checkpoint for (env ID, method), by the precedence in the module docstring.

    The rule: the sources the caller named (``registry``, then ``checkpoint_dir``) must
    hold it, else :class:`CheckpointNotFoundError` (shaping with another potential than
    the one asked for would be silently wrong). With none named, the first of the
    env-variable registries, env-variable directories and the user registry that holds
    it wins, then the package's registry; None if no source has it.
    """
    named = [_Source("registry", registry, "registry=")] if registry else []
    named += [_Source("dir", checkpoint_dir, "checkpoint_dir=")] if checkpoint_dir else []
    if named:
        entry = _first_found(named, env_id, method)
        if entry is None:
            raise CheckpointNotFoundError(
                f"no {method!r} potential for {env_id} in "
                + " or ".join(map(str, named))
                + f" (a directory must hold {env_id}/{method}.safetensors and .json)."
            )
        return entry
    var = f"${REGISTRY_ENV_VAR}"
    fallback = [_Source("registry", r, var) for r in _env_paths(REGISTRY_ENV_VAR)]
    fallback += list(_env_dirs())
    if user_registry_path().is_file():
        fallback.append(_Source("registry", user_registry_path(), "the user registry"))
    entry = _first_found(fallback, env_id, method)
    return entry if entry is not None else package_registry().checkpoints.get((env_id, method))


def fit_command(env_id: str, method: str, task: TaskEntry | None) -> str:
    """The ``potentials.fit`` command that would make the missing checkpoint."""
    name = task.name if task else "<task>"
    if task and task.requires:  # Adroit: the D4RL data (SAC cannot make it from scratch)
        ds = " ".join(f"--dataset D4RL/{name}/{lv}-v2" for lv in ("human", "cloned", "expert"))
    else:
        version = task.datasets.version if task and task.datasets else 0
        levels = ("simple", "medium", "expert")
        ds = " ".join(f"--dataset confounded/{name}/{lv}-v{version}" for lv in levels)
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
    data = _read_yaml(reg) if reg.is_file() else None
    data = data or {"version": 1, "checkpoints": {}}
    _parse(data, reg.absolute())  # refuse to extend a file that is not a registry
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


_MOVED_TO_IDS = ("confounded_id", "parse_confounded_id")


def __getattr__(name: str) -> object:
    """The ID grammar moved to :mod:`confounded_envs.ids`; the old names still work."""
    if name in _MOVED_TO_IDS:
        warnings.warn(
            f"confounded_envs.registry.{name} moved to confounded_envs.ids.{name}",
            DeprecationWarning,
            stacklevel=2,
        )
        from confounded_envs import ids

        return getattr(ids, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
