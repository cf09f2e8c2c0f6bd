"""Finding, fetching and writing Minari datasets (local first; the remote only when asked).

Dataset IDs made by ``potentials.collect`` are ``confounded/<name>/<level>-v<N>``
(:mod:`potentials.dataset_ids`, re-exported here). Official Minari IDs (``mujoco/hopper/expert-v0``,
``D4RL/door/human-v2``) work the same way once they are in the local Minari
directory (``$MINARI_DATASETS_PATH``, default ``~/.minari/datasets``).
``download=True`` tries Minari's remote, and fails within seconds when it is not
reachable.

This module imports neither torch nor stable-baselines3.
"""

from __future__ import annotations

import os
import shutil
import socket
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import gymnasium as gym
import minari
import numpy as np
from minari.data_collector import EpisodeBuffer
from minari.storage.datasets_root_dir import get_dataset_path

from confounded_envs.errors import UserError
from confounded_envs.provenance import requirements
from confounded_envs.registry import package_registry
from potentials.dataset_ids import NAMESPACE, dataset_id, dataset_version  # re-exported
from potentials.diskfull import DiskFullError, disk_full_is_user_error

__all__ = [
    "NAMESPACE",
    "ADROIT_DATASETS",
    "DatasetNotFoundError",
    "DatasetUnreachableError",
    "DatasetExistsError",
    "dataset_id",
    "dataset_version",
    "dataset_path",
    "datasets_root",
    "is_local",
    "collect_command",
    "local_command",
    "remote_endpoint",
    "fetch_dataset",
    "episode_field",
    "write_dataset",
]

# SAC does not learn the Adroit hands from scratch at our budgets; use D4RL's.
ADROIT_DATASETS = {
    "AdroitHandDoor-v1": ("D4RL/door/human-v2", "D4RL/door/cloned-v2", "D4RL/door/expert-v2"),
    "AdroitHandRelocate-v1": (
        "D4RL/relocate/human-v2",
        "D4RL/relocate/cloned-v2",
        "D4RL/relocate/expert-v2",
    ),
}
DEFAULT_TIMEOUT_S = 5.0
STAGING = ".staging"  # the hidden folder of the datasets root that writes go through


class DatasetNotFoundError(UserError, FileNotFoundError):
    """A dataset is not in the local Minari directory (and was not, or could not be, downloaded).

    A :class:`~confounded_envs.errors.UserError` (the CLIs print it as one line) and a
    ``FileNotFoundError`` (what ``except`` clauses written before it expect).
    """


class DatasetUnreachableError(DatasetNotFoundError):
    """``download=True`` but Minari's remote cannot be reached (offline, firewall, ...)."""


class DatasetExistsError(UserError, FileExistsError):
    """The dataset to write is already there and ``overwrite`` was not given."""


def datasets_root() -> Path:
    """The local Minari directory searched: ``$MINARI_DATASETS_PATH`` or ``~/.minari/datasets``."""
    return Path(get_dataset_path())


def dataset_path(dataset_id: str) -> Path:
    """Where ``dataset_id`` is (or would be) in the local Minari directory."""
    return Path(get_dataset_path(dataset_id))


def is_local(dataset_id: str) -> bool:
    return (Path(get_dataset_path(dataset_id)) / "data").is_dir()


def _parse(dataset_id: str) -> tuple[str | None, str | None, str]:
    """``confounded/hopper/expert-v0`` -> (namespace, name, level)."""
    parts = dataset_id.split("/")
    level = parts[-1].rsplit("-v", 1)[0]
    namespace = parts[0] if len(parts) >= 2 else None
    name = parts[-2] if len(parts) >= 2 else None
    return namespace, name, level


def _base_id_for(name: str | None) -> str | None:
    for base_id, task in package_registry().tasks.items():
        if task.name == name:
            return base_id
    return None


def local_command(dataset_id: str) -> str | None:
    """The ``potentials.collect`` command that makes ``dataset_id`` (or our equivalent of an
    official ID) locally; ``None`` for the D4RL Adroit data, which we do not make."""
    namespace, name, level = _parse(dataset_id)
    base_id = _base_id_for(name)
    if base_id in ADROIT_DATASETS or namespace == "D4RL":
        return None
    task = base_id or "<task, e.g. Hopper-v5>"
    if namespace and namespace != NAMESPACE:  # official ID (mujoco/hopper/expert-v0)
        return f"python -m potentials.collect --task {task} --levels simple,medium,expert"
    if level.startswith("tiny"):
        extra = "" if level == "tiny" else f" --levels {level}"
        return f"python -m potentials.collect --task {task} --tiny{extra}"
    if level in ("simple", "medium", "expert"):  # the three come from one SAC run
        return _sac_levels_command(task, dataset_id)
    return f"python -m potentials.collect --task {task} --levels {level}"


def _sac_levels_command(task: str, dataset_id: str) -> str:
    """The command for a SAC level: the registry's recipe for its current version."""
    entry = package_registry().task(task)
    current = entry.datasets.version if entry and entry.datasets else 0
    found = dataset_version(dataset_id)
    version = current if found is None else found
    if entry and entry.datasets and version == current:
        return f"python -m potentials.collect --task {task}"
    budgets = V0_BUDGETS.get(task, V0_BUDGETS["other"]) if version == 0 else None
    flags = f" --budgets {','.join(map(str, budgets))}" if budgets else ""
    return (
        f"python -m potentials.collect --task {task} --levels simple,medium,expert"
        f"{flags} --dataset-version {version}"
    )


# The fixed SAC budgets of the v0 datasets (2026-12-14, docs/datasets.md's history),
# which the packaged potentials were fitted on; v1 and later are registry.yaml's.
V0_BUDGETS = {"Hopper-v5": (10_000, 40_000, 120_000), "other": (5_000, 20_000, 50_000)}


def collect_command(dataset_id: str) -> str:
    """How to get ``dataset_id``: the local command, and/or ``--download`` for official IDs."""
    namespace, _, _ = _parse(dataset_id)
    local = local_command(dataset_id)
    download = f"python -m potentials.collect --download {dataset_id}"
    if local is None:
        return download
    if namespace and namespace != NAMESPACE:
        return f"{download}  (or make our own equivalent: {local})"
    return local


def _root_description() -> str:
    root = datasets_root()
    how = "$MINARI_DATASETS_PATH" if os.environ.get("MINARI_DATASETS_PATH") else "default"
    return f"{root} ({how})"


def remote_endpoint() -> tuple[str, int, str]:
    """(host, port, remote) of Minari's remote: ``$MINARI_REMOTE`` (default ``hf://farama-minari``).

    For ``hf://`` remotes the host comes from ``$HF_ENDPOINT`` (default huggingface.co).
    """
    from minari.storage.remotes import DEFAULT_REMOTE

    remote = os.environ.get("MINARI_REMOTE", DEFAULT_REMOTE)
    kind = remote.split("://", 1)[0]
    url = (
        os.environ.get("HF_ENDPOINT", "https://huggingface.co")
        if kind == "hf"
        else "https://storage.googleapis.com"
    )
    u = urlparse(url)
    return u.hostname or "huggingface.co", u.port or (80 if u.scheme == "http" else 443), remote


def _unreachable(dataset_id: str, why: str) -> DatasetUnreachableError:
    local = local_command(dataset_id)
    instead = (
        f"Without network access make the data locally instead: {local} "
        if local
        else "It cannot be made locally (SAC does not learn the Adroit hands from scratch); "
        "copy the dataset directory from a machine with network access into "
    )
    where = "(local datasets are looked up in " if local else ""
    return DatasetUnreachableError(
        f"dataset {dataset_id!r} is not reachable: {why}. {instead}{where}"
        f"{_root_description()}{')' if local else ''}."
    )


def fetch_dataset(
    dataset_id: str, download: bool = False, timeout: float = DEFAULT_TIMEOUT_S
) -> minari.MinariDataset:
    """Load ``dataset_id`` from the local Minari directory; download it only if ``download``.

    Raises:
        DatasetNotFoundError: not local and ``download`` is false; the message names the
            dataset, the directory searched and the command that makes it.
        DatasetUnreachableError: ``download`` but the remote does not answer within
            ``timeout`` seconds, or the download fails.
    """
    if is_local(dataset_id):
        return minari.load_dataset(dataset_id)
    if not download:
        raise DatasetNotFoundError(
            f"dataset {dataset_id!r} is not in the local Minari directory "
            f"{_root_description()}; make it with: {collect_command(dataset_id)} (with the "
            "same MINARI_DATASETS_PATH), or, for an official Minari ID, pass --download / "
            "download=True where the Minari remote is reachable."
        )
    host, port, remote = remote_endpoint()
    proxy = os.environ.get("HTTPS_PROXY") or os.environ.get("https_proxy")
    probe = (host, port)
    if proxy:  # through a proxy, the proxy is what must answer
        u = urlparse(proxy if "://" in proxy else f"http://{proxy}")
        probe = (u.hostname or host, u.port or 8080)
    try:
        socket.create_connection(probe, timeout=timeout).close()
    except OSError as e:
        via = f" via proxy {probe[0]}:{probe[1]}" if proxy else ""
        raise _unreachable(
            dataset_id, f"Minari's remote {remote} ({host}:{port}{via}) did not answer ({e})"
        ) from None
    try:
        minari.download_dataset(dataset_id)
    except ImportError as e:
        raise _unreachable(dataset_id, f"{e} (downloads need pip install 'minari[hf]')") from None
    except Exception as e:  # network errors of the remote's client, unknown remote IDs
        raise _unreachable(dataset_id, f"the download failed: {type(e).__name__}: {e}") from None
    return minari.load_dataset(dataset_id)


def episode_field(episode: Any, name: str) -> np.ndarray:
    """``episode[name]`` for a mapping, ``episode.name`` for Minari's ``EpisodeData``."""
    value = episode[name] if isinstance(episode, Mapping) else getattr(episode, name)
    return np.asarray(value)


def code_permalink() -> str:
    """What made the dataset: the package version and, from a git checkout, its commit.

    The project has no public URL yet, so this names the code rather than linking it;
    docs/datasets.md says so.
    """
    import confounded_envs
    from confounded_envs.provenance import source_revision

    rev = source_revision()
    where = f", git {rev}" if rev else ""
    return f"confounded-envs {confounded_envs.__version__}{where}: potentials/collect"


def write_dataset(
    dataset_id: str,
    episodes: Sequence[Mapping[str, np.ndarray]] | Iterable[Any],
    env: str | gym.Env,
    *,
    algorithm_name: str,
    description: str,
    author: str = "confounded-envs potentials.collect",
    ref_min_score: float | None = None,
    ref_max_score: float | None = None,
    metadata: Mapping[str, Any] | None = None,
    overwrite: bool = False,
) -> minari.MinariDataset:
    """Write episodes as a Minari dataset without ``DataCollector`` (which needs jax).

    Each episode has ``observations`` (T+1 rows: the reset observation and every next
    observation), ``actions``, ``rewards``, ``terminations``, ``truncations`` (T rows) and
    optionally ``seed``. ``env`` is the base task (ID or env), used for both
    ``env_spec`` and ``eval_env_spec``. ``metadata`` is added to the dataset's metadata
    (budget, seeds, ...). Reference scores are stored when ``ref_max_score`` is given.
    """
    final = Path(get_dataset_path(dataset_id))
    if final.exists() and not overwrite:
        raise DatasetExistsError(
            f"dataset {dataset_id!r} already exists in {_root_description()}; "
            "pass overwrite=True (--overwrite) to replace it."
        )
    buffers = []
    for i, ep in enumerate(episodes):
        seed = ep.get("seed") if isinstance(ep, Mapping) else None
        obs = episode_field(ep, "observations").astype(np.float64, copy=False)
        T = len(episode_field(ep, "rewards"))
        if obs.shape[0] != T + 1:
            raise UserError(
                f"episode {i} of {dataset_id}: observations has {obs.shape[0]} rows, expected "
                f"{T + 1} (T+1 for T={T} steps: the reset observation, then one per step)."
            )
        buffers.append(
            EpisodeBuffer(
                id=i,
                seed=None if seed is None else int(seed),
                observations=obs,
                actions=episode_field(ep, "actions").astype(np.float32, copy=False),
                rewards=episode_field(ep, "rewards").astype(np.float64, copy=False),
                terminations=episode_field(ep, "terminations").astype(bool, copy=False),
                truncations=episode_field(ep, "truncations").astype(bool, copy=False),
            )
        )
    if not buffers:
        raise UserError(f"no episodes to write for {dataset_id}; pass at least one episode.")
    spec = env if isinstance(env, str) else env.spec
    # Written whole in a hidden folder of the root, then moved in with one rename: a kill
    # mid-write leaves no half dataset where is_local() would find it and a rerun keep it.
    staging_root = staging_root_of(datasets_root())
    staged = staging_root / dataset_id
    shutil.rmtree(staged, ignore_errors=True)  # a killed write's leftovers
    try:
        with disk_full_is_user_error(staged), _minari_root(staging_root):
            dataset = minari.create_dataset_from_buffers(
                dataset_id=dataset_id,
                buffer=buffers,
                env=spec,
                eval_env=spec,
                algorithm_name=algorithm_name,
                author=author,
                code_permalink=code_permalink(),
                requirements=requirements(),
                ref_min_score=ref_min_score,
                ref_max_score=ref_max_score,
                num_episodes_average_score=int((metadata or {}).get("ref_episodes", 100)),
                description=description,
            )
            if metadata:
                dataset.storage.update_metadata(dict(metadata))
    except DiskFullError:
        shutil.rmtree(staged, ignore_errors=True)
        raise
    if final.exists():  # overwrite: the old one goes only once the new one is whole
        shutil.rmtree(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    os.replace(staged, final)
    return minari.load_dataset(dataset_id)


def staging_root_of(root: Path) -> Path:
    """Where :func:`write_dataset` writes before the rename: ``<root>/.staging``, inside
    the root (on its file system, so the rename is atomic) and hidden (Minari's listing
    skips hidden folders, and so does ``collect --report``)."""
    return root / STAGING


@contextmanager
def _minari_root(root: Path) -> Iterator[None]:
    """Minari's datasets root is ``root`` inside (Minari reads the variable at each call)."""
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        yield
    finally:
        if old is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = old
