"""The one offline data path: Minari datasets -> masked transitions.

Fitting, diagnostics and tests all go through :func:`load_transitions` (or
:func:`transitions_from_arrays` for in-memory episodes). Datasets store the
base task's full observation; the confounded env's mask is applied here, through
``confounded_envs.masks.Mask`` (the one place masks are defined), so the
visible part is exactly what the agent sees online and the hidden part is kept
for diagnostics.

Example (needs the datasets: ``python -m potentials.collect --task Hopper-v5``):
    >>> from potentials.transitions import load_transitions
    >>> tr = load_transitions(["confounded/hopper/simple-v1",  # doctest: +SKIP
    ...                        "confounded/hopper/expert-v1"], "ConfoundedHopper-v5-mask2")
    >>> tr.obs.shape[1], tr.hidden_obs.shape[1]       # 10 visible, 1 hidden  # doctest: +SKIP
    (10, 1)
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

import confounded_envs  # noqa: F401  (registers the confounded IDs)
from confounded_envs.errors import UserError
from confounded_envs.ids import parse_confounded_id
from confounded_envs.masks import Mask
from confounded_envs.registry import package_registry
from confounded_envs.wrappers.mask_observation import box_1d
from potentials.minari_io import collect_command, dataset_path, episode_field, fetch_dataset

__all__ = [
    "Transitions",
    "EnvInfo",
    "resolve_env",
    "load_transitions",
    "transitions_from_arrays",
]


@dataclass(frozen=True)
class Transitions:
    """Pooled transitions of one or more datasets, masked for ``env_id``.

    Row ``i`` is the step ``obs[i] --actions[i]--> next_obs[i]`` with reward
    ``rewards[i]``; the steps of an episode are contiguous and in time order.
    ``terminated[i]`` marks a true terminal state (no bootstrapping past it),
    ``truncated[i]`` a time-limit cut. ``episode`` ids run 0..n_episodes-1 over
    the pooled datasets; ``dataset_index`` points into ``dataset_ids``.
    """

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    episode: np.ndarray
    hidden_obs: np.ndarray
    next_hidden_obs: np.ndarray
    dataset_index: np.ndarray
    env_id: str
    base_id: str
    mask: tuple[int, ...]
    dataset_ids: tuple[str, ...]
    action_low: np.ndarray
    action_high: np.ndarray

    def __post_init__(self):
        n = len(self.rewards)
        fields = (
            "obs",
            "actions",
            "next_obs",
            "terminated",
            "truncated",
            "episode",
            "hidden_obs",
            "next_hidden_obs",
            "dataset_index",
        )
        for name in fields:
            if (m := len(getattr(self, name))) != n:
                raise UserError(
                    f"Transitions.{name} has {m} rows, not {n} (one per reward); give every "
                    "field one row per transition."
                )

    def __len__(self) -> int:
        return int(self.rewards.shape[0])

    @property
    def n_episodes(self) -> int:
        return int(self.episode.max()) + 1 if len(self) else 0

    def episode_lengths(self) -> np.ndarray:
        """(n_episodes,) number of steps of each episode."""
        return np.bincount(self.episode, minlength=self.n_episodes)

    def episode_returns(self) -> np.ndarray:
        """(n_episodes,) float64 undiscounted return of each episode, indexed by episode id."""
        return np.bincount(
            self.episode, weights=self.rewards.astype(np.float64), minlength=self.n_episodes
        )

    def episode_dataset(self) -> np.ndarray:
        """(n_episodes,) the dataset index of each episode."""
        out = np.zeros(self.n_episodes, dtype=np.int64)
        out[self.episode] = self.dataset_index
        return out

    def returns_to_go(self, gamma: float) -> np.ndarray:
        """(N,) float64 discounted return-to-go within each episode.

        ``G[i] = r[i] + gamma * G[i+1]`` within an episode, ``G = r`` at its last step;
        truncated episodes are not bootstrapped (the data has no value estimate).
        """
        r = self.rewards.astype(np.float64)
        out = np.empty_like(r)
        starts = np.flatnonzero(np.r_[True, self.episode[1:] != self.episode[:-1]])
        ends = np.r_[starts[1:], len(r)]
        for s, e in zip(starts, ends, strict=True):
            acc = 0.0
            seg = r[s:e]
            res = out[s:e]
            for j in range(e - s - 1, -1, -1):
                acc = seg[j] + gamma * acc
                res[j] = acc
        return out


@dataclass(frozen=True)
class EnvInfo:
    """What the data path needs to know about a confounded env ID."""

    env_id: str
    base_id: str
    mask: Mask
    action_low: np.ndarray
    action_high: np.ndarray


def resolve_env(env_id: str) -> EnvInfo:
    """Base task, mask and action bounds of a confounded ID such as ``ConfoundedHopper-v5-mask2``.

    Raises:
        UserError: ``env_id`` is not registered, or is not a confounded ID.
    """
    how = (
        "Register one with confounded_envs.register_confounded(BASE_ID, mask=[...]) "
        "(e.g. register_confounded('Hopper-v5', mask=[2]) -> 'ConfoundedHopper-v5-mask2'); "
        f"registered: {', '.join(confounded_envs.registered_ids()[:4])}, ..."
    )
    if env_id not in gym.registry:
        raise UserError(f"unknown env ID {env_id!r}. {how}")
    parsed = parse_confounded_id(env_id)
    if parsed is None:
        raise UserError(
            f"{env_id!r} is not a confounded env ID (no base_id/mask in its spec). {how}"
        )
    base_id, mask = parsed
    task = package_registry().task(base_id)
    if task is not None:
        obs_dim = task.obs_dim
        env = None
    else:
        env = gym.make(base_id)
        obs_dim = int(box_1d(env.observation_space, base_id).shape[0])
    env = env or gym.make(env_id)
    space = env.action_space
    env.close()
    if not isinstance(space, gym.spaces.Box):
        raise UserError(f"{env_id} has action space {space}; the offline data needs a Box.")
    return EnvInfo(
        env_id=env_id,
        base_id=base_id,
        mask=Mask.create(mask, obs_dim),
        action_low=np.asarray(space.low, dtype=np.float32),
        action_high=np.asarray(space.high, dtype=np.float32),
    )


def _check_finite(name: str, field: str, value: np.ndarray, episode: int) -> None:
    if not np.all(np.isfinite(value)):
        bad = int(np.size(value) - np.count_nonzero(np.isfinite(value)))
        raise UserError(
            f"dataset {name!r} has {bad} NaN/inf values in {field} (episode {episode}); "
            "remove or recollect these episodes."
        )


def _episode_arrays(ep: Any, name: str, i: int, info: EnvInfo) -> dict[str, np.ndarray]:
    obs = episode_field(ep, "observations")
    actions = episode_field(ep, "actions")
    rewards = episode_field(ep, "rewards").reshape(-1)
    term = episode_field(ep, "terminations").reshape(-1).astype(bool)
    trunc = episode_field(ep, "truncations").reshape(-1).astype(bool)
    T = rewards.shape[0]
    if obs.ndim != 2 or obs.shape[-1] != info.mask.obs_dim:
        size = obs.shape[-1] if obs.ndim >= 1 else "scalar"
        raise UserError(
            f"dataset {name!r} has {size}-dim observations but {info.env_id} (base task "
            f"{info.base_id}) expects {info.mask.obs_dim}-dim full observations of "
            f"{info.base_id}; was the dataset made for another task?"
        )
    act_dim = info.action_low.shape[0]
    if actions.ndim != 2 or actions.shape[-1] != act_dim:
        raise UserError(
            f"dataset {name!r} has actions of shape {actions.shape[1:]} but {info.env_id} "
            f"has {act_dim}-dim actions; was the dataset made for another task?"
        )
    if obs.shape[0] != T + 1 or actions.shape[0] != T or term.shape[0] != T or trunc.shape[0] != T:
        raise UserError(
            f"dataset {name!r}, episode {i}: {obs.shape[0]} observations, {actions.shape[0]} "
            f"actions, {T} rewards, {term.shape[0]} terminations, {trunc.shape[0]} "
            "truncations; expected T+1 observations and T of the others."
        )
    for field, value in (("observations", obs), ("actions", actions), ("rewards", rewards)):
        _check_finite(name, field, value, i)
    return {"obs": obs, "actions": actions, "rewards": rewards, "term": term, "trunc": trunc}


def _build(groups: Sequence[tuple[str, Iterable[Any]]], info: EnvInfo) -> Transitions:
    cols: dict[str, list[np.ndarray]] = {
        k: [] for k in ("obs", "next", "actions", "rewards", "term", "trunc", "ep", "ds")
    }
    n_ep = 0
    for d, (name, episodes) in enumerate(groups):
        count = 0
        for i, ep in enumerate(episodes):
            a = _episode_arrays(ep, name, i, info)
            T = a["rewards"].shape[0]
            if T == 0:
                continue
            cols["obs"].append(a["obs"][:-1])
            cols["next"].append(a["obs"][1:])
            cols["actions"].append(a["actions"])
            cols["rewards"].append(a["rewards"])
            cols["term"].append(a["term"])
            cols["trunc"].append(a["trunc"])
            cols["ep"].append(np.full(T, n_ep, dtype=np.int64))
            cols["ds"].append(np.full(T, d, dtype=np.int64))
            n_ep += 1
            count += 1
        if count == 0:
            raise UserError(f"dataset {name!r} has no steps.")
    cat = {k: np.concatenate(v) for k, v in cols.items()}
    vis, hid = info.mask.split(cat["obs"])
    nvis, nhid = info.mask.split(cat["next"])
    f32 = np.float32
    return Transitions(
        obs=np.ascontiguousarray(vis, dtype=f32),
        actions=cat["actions"].astype(f32),
        rewards=cat["rewards"].astype(f32),
        next_obs=np.ascontiguousarray(nvis, dtype=f32),
        terminated=cat["term"],
        truncated=cat["trunc"],
        episode=cat["ep"],
        hidden_obs=np.ascontiguousarray(hid, dtype=f32),
        next_hidden_obs=np.ascontiguousarray(nhid, dtype=f32),
        dataset_index=cat["ds"],
        env_id=info.env_id,
        base_id=info.base_id,
        mask=info.mask.dims,
        dataset_ids=tuple(name for name, _ in groups),
        action_low=info.action_low,
        action_high=info.action_high,
    )


def load_transitions(
    dataset_ids: Sequence[str], env_id: str, download: bool = False
) -> Transitions:
    """Load and pool Minari datasets as transitions masked for ``env_id``.

    Args:
        dataset_ids: local Minari IDs (``confounded/hopper/expert-v1``, or official ones
            such as ``mujoco/hopper/expert-v0`` once downloaded).
        env_id: a confounded ID, e.g. ``ConfoundedHopper-v5-mask2``.
        download: try Minari's remote for datasets that are not local.

    Raises:
        potentials.minari_io.DatasetNotFoundError: a dataset is not local (message: the
            directory searched and the ``python -m potentials.collect`` command).
        UserError: unknown env ID; a dataset whose observation (or action) size is not
            the base task's; NaN/inf in observations, actions or rewards.
    """
    if isinstance(dataset_ids, str):
        dataset_ids = [dataset_ids]
    if not dataset_ids:
        raise UserError("no dataset IDs given.")
    info = resolve_env(env_id)
    groups = []
    for ds_id in dataset_ids:
        ds = fetch_dataset(ds_id, download=download)
        shape = ds.observation_space.shape
        if shape is None or len(shape) != 1 or shape[0] != info.mask.obs_dim:
            raise UserError(
                f"dataset {ds_id!r} ({dataset_path(ds_id)}) has observations of shape "
                f"{shape} but {env_id} (base task {info.base_id}) expects "
                f"({info.mask.obs_dim},) full observations of {info.base_id}; was it made "
                f"for another task? Pass a dataset of {info.base_id}, or, if this one should "
                f"be, remake it with: {collect_command(ds_id)}"
            )
        groups.append((ds_id, ds.iterate_episodes()))
    return _build(groups, info)


def transitions_from_arrays(
    episodes: Sequence[Any],
    env_id: str,
    dataset_ids: Sequence[str] = ("arrays",),
    episode_dataset: Sequence[int] | None = None,
) -> Transitions:
    """Build :class:`Transitions` from in-memory episodes (tests, synthetic data).

    Each episode is a mapping (or object) with ``observations`` (T+1, obs_dim) full
    observations of the base task, ``actions`` (T, act_dim), ``rewards``,
    ``terminations`` and ``truncations`` (T,). ``episode_dataset[k]`` is the index into
    ``dataset_ids`` of episode ``k`` (default: all in the first). Same checks as
    :func:`load_transitions`.
    """
    info = resolve_env(env_id)
    ids = tuple(dataset_ids)
    owner = [0] * len(episodes) if episode_dataset is None else list(episode_dataset)
    if len(owner) != len(episodes) or any(not 0 <= d < len(ids) for d in owner):
        raise UserError(
            f"episode_dataset must give, for each of the {len(episodes)} episodes, an index "
            f"into dataset_ids (0..{len(ids) - 1})."
        )
    # Keep episode order; group per dataset only for naming in error messages.
    groups: list[tuple[str, list[Any]]] = []
    for ep, d in zip(episodes, owner, strict=True):
        if groups and groups[-1][0] == ids[d] and groups[-1][1] is not None:
            groups[-1][1].append(ep)
        else:
            groups.append((ids[d], [ep]))
    tr = _build(groups, info)
    # _build numbered the groups in order; map them back to indices into ids.
    group_to_ds = np.array([ids.index(name) for name, _ in groups], dtype=np.int64)
    return Transitions(
        **{**tr.__dict__, "dataset_index": group_to_ds[tr.dataset_index], "dataset_ids": ids}
    )
