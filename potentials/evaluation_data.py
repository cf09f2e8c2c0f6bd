"""The states a checkpoint is judged on, and its potential on them as the env applies it.

A checkpoint's data is either its fitting datasets (``minari``: ``metadata.datasets`` in the
local Minari directory) or the task's committed sample (``sample``:
``tests/data/<task>_sample.npz`` of a source checkout, 5000 seeded rows of the pooled
simple, medium and expert datasets, ``<task>_sample_v<N>.npz`` for the datasets' version
N > 0; a wheel install has none). Either way an
:class:`EvalData` holds the masked observations, the discounted return-to-go of the
rewards normalised with the checkpoint's own statistics (the potential's units) and the
steps from each state to a termination.

NOTE (truncated episodes): the return-to-go is summed to the episode's last step and not
bootstrapped at a time-limit cut (the data has no value estimate), as the fit's own
evaluation does. Near such a cut it undercounts the state's value (by ``gamma**k`` of the
tail, ``k`` steps from the cut); an upper bound looks looser there, never unsound.

NOTE (steps to a termination): the Minari data marks terminations, so a truncated episode's
states are never "near a fall". The committed samples (made before they recorded it) keep
only the steps to the episode's end, so there every end counts as a termination: the
states "away from falls" are then those at least 20 steps from any end, a subset of the
exact set. ``scripts/make_test_sample.py`` now writes ``terminated_end``, which is used
when present.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from confounded_envs.checkpoints import CheckpointMetadata
from confounded_envs.errors import UserError
from confounded_envs.masks import Mask
from confounded_envs.potential import MLPPotential
from confounded_envs.registry import package_registry
from potentials.dataset_ids import NAMESPACE, dataset_version

__all__ = [
    "ROOT",
    "DATA_MODES",
    "MAX_STATES",
    "EvalData",
    "committed_sample",
    "sample_label",
    "sample_obs",
    "potential_values",
    "normalised_rtg",
    "steps_to_termination",
    "sample_data",
    "minari_data",
    "eval_data",
]

# The source checkout (the samples are test data: a wheel install has none).
ROOT = Path(__file__).resolve().parents[1]
DATA_MODES = ("auto", "minari", "sample", "none")
"""``auto``: Minari when all the checkpoint's datasets are local, else the committed sample,
else none; ``minari`` / ``sample``: only that source; ``none``: metadata only"""
MAX_STATES = 100_000
"""Minari data is judged on this many seeded states at most (the statistics are means and
rank correlations; the CQL potential costs 10 network calls per state)"""
_CHUNK = 65536  # rows per potential call: bounds the hidden activations' memory

DataMode = Literal["auto", "minari", "sample", "none"]


@dataclass(frozen=True)
class EvalData:
    """States of a checkpoint's data, in the potential's units.

    ``obs`` (N, obs_dim) as the env shows them (masked); ``rtg`` (N,) the discounted
    return-to-go of the normalised rewards; ``steps_to_termination`` (N,) steps to the
    episode's termination (1 on the terminating step, ``inf`` for none);
    ``exact_terminations`` False when every episode end was counted as a termination.
    """

    obs: np.ndarray
    rtg: np.ndarray
    steps_to_termination: np.ndarray
    kind: Literal["minari", "sample"]
    label: str
    exact_terminations: bool


def committed_sample(base_id: str, datasets: Sequence[str] = ()) -> Path | None:
    """The committed sample of ``base_id``'s data, if this checkout has it.

    ``datasets`` (a checkpoint's fitting data) picks the data version: the v0 sample is
    ``tests/data/<task>_sample.npz``, a later one ``<task>_sample_v<N>.npz``, so that a
    checkpoint is judged on a sample of the datasets it was fitted on.
    """
    task = package_registry().task(base_id)
    ours = [v for ds in datasets if ds.startswith(NAMESPACE + "/") and (v := dataset_version(ds))]
    suffix = f"_v{max(ours)}" if ours else ""
    path = ROOT / "tests" / "data" / f"{task.name if task else '?'}_sample{suffix}.npz"
    return path if task is not None and path.is_file() else None


def sample_label(path: Path) -> str:
    """A sample's name as recorded: relative to the checkout, so it reads the same anywhere."""
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def _load_sample(meta: CheckpointMetadata, path: Path) -> dict[str, np.ndarray]:
    """The sample's arrays, after checking its observations fit the checkpoint's task."""
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    obs = arrays["obs"]
    if obs.ndim != 2 or obs.shape[1] != meta.base_obs_dim:
        raise UserError(
            f"{path} has observations of shape {obs.shape[1:]} but {meta.env_id} (base task "
            f"{meta.base_id}) expects ({meta.base_obs_dim},) full observations; remake it with "
            f"python scripts/make_test_sample.py --task {meta.base_id}."
        )
    return arrays


def sample_obs(meta: CheckpointMetadata, path: Path) -> np.ndarray:
    """The sample's full observations, masked as the checkpoint's env masks them."""
    full = _load_sample(meta, path)["obs"]
    return Mask.create(meta.mask, obs_dim=meta.base_obs_dim).split(full)[0]


def potential_values(pot: MLPPotential, obs: np.ndarray) -> np.ndarray:
    """``pot`` on the (masked) observations ``obs``, in chunks, as float64 (before beta)."""
    parts = [pot(obs[i : i + _CHUNK]) for i in range(0, len(obs), _CHUNK)]
    return np.concatenate(parts).astype(np.float64) if parts else np.zeros(0)


def normalised_rtg(tr, mean: float, std: float, gamma: float) -> np.ndarray:
    """Discounted return-to-go of the rewards ``(r - mean) / std`` of
    :class:`potentials.transitions.Transitions` (what a potential is compared with)."""
    y = (tr.rewards.astype(np.float64) - mean) / std
    return dataclasses.replace(tr, rewards=y).returns_to_go(gamma)


def steps_to_termination(tr) -> np.ndarray:
    """(N,) steps from each row to its episode's termination: 1 on the terminating step,
    ``inf`` in an episode that ends without one (truncated, or cut by the data)."""
    ep = tr.episode
    last = np.r_[ep[1:] != ep[:-1], True]  # the last row of each episode
    end = np.flatnonzero(last)[np.searchsorted(np.flatnonzero(last), np.arange(len(ep)))]
    steps = (end - np.arange(len(ep)) + 1).astype(np.float64)
    steps[~tr.terminated[end].astype(bool)] = np.inf
    return steps


def _matches(meta: CheckpointMetadata, arrays: dict[str, np.ndarray]) -> bool:
    """Whether a sample is of the checkpoint's data: the same datasets (in any order)."""
    return "datasets" not in arrays or sorted(map(str, arrays["datasets"])) == sorted(meta.datasets)


def sample_data(meta: CheckpointMetadata, path: Path) -> EvalData | None:
    """The committed sample ``path`` for ``meta``; None when it is of other datasets.

    Raises:
        UserError: its observations are not the task's, or its discount is not the
            checkpoint's (the return-to-go could not be renormalised).
    """
    arrays = _load_sample(meta, path)
    if not _matches(meta, arrays):
        return None
    g = float(arrays["gamma"])
    if not np.isclose(g, meta.gamma):
        raise UserError(
            f"{path} holds returns-to-go discounted with gamma {g}, but {meta.env_id}'s "
            f"{meta.method} checkpoint uses gamma {meta.gamma}; remake the sample with "
            f"python scripts/make_test_sample.py --task {meta.base_id} --gamma {meta.gamma}, "
            "or use --data minari."
        )
    rem = arrays["remaining"].astype(np.float64)
    m, s = meta.reward_normalisation["mean"], meta.reward_normalisation["std"]
    # The sample holds the raw discounted return-to-go: subtract the discounted mean over
    # the remaining steps, then scale, to get that of the normalised rewards.
    rtg = (arrays["rtg"] - m * (1 - g**rem) / (1 - g)) / s
    exact = "terminated_end" in arrays
    steps = np.where(arrays["terminated_end"], rem, np.inf) if exact else rem
    return EvalData(
        obs=Mask.create(meta.mask, obs_dim=meta.base_obs_dim).split(arrays["obs"])[0],
        rtg=rtg,
        steps_to_termination=steps,
        kind="sample",
        label=sample_label(path),
        exact_terminations=exact,
    )


def _transitions(meta: CheckpointMetadata, cache: dict | None):
    """The checkpoint's datasets, through ``cache`` (one entry: the methods of an ID in
    a row share one load) when given."""
    from potentials.transitions import load_transitions

    key = (tuple(meta.datasets), meta.env_id)
    if cache is not None and key in cache:
        return cache[key]
    tr = load_transitions(meta.datasets, meta.env_id)
    if cache is not None:
        cache.clear()
        cache[key] = tr
    return tr


def minari_data(
    meta: CheckpointMetadata, max_states: int = MAX_STATES, cache: dict | None = None
) -> EvalData:
    """The checkpoint's fitting datasets from the local Minari directory (at most
    ``max_states`` seeded states, drawn after the returns-to-go are summed).

    Raises:
        potentials.minari_io.DatasetNotFoundError: a dataset is not local (the message
            names the directory searched and the collect command).
        UserError: a dataset's observations are not the task's.
    """
    if not meta.datasets:
        raise UserError(f"{meta.env_id}'s {meta.method} checkpoint names no datasets.")
    tr = _transitions(meta, cache)
    m, s = meta.reward_normalisation["mean"], meta.reward_normalisation["std"]
    rtg, steps = normalised_rtg(tr, m, s, meta.gamma), steps_to_termination(tr)
    rows = np.arange(len(tr))
    if len(rows) > max_states:
        rows = np.sort(np.random.default_rng(0).choice(len(tr), max_states, replace=False))
    return EvalData(
        obs=tr.obs[rows],
        rtg=rtg[rows],
        steps_to_termination=steps[rows],
        kind="minari",
        label="minari: " + ", ".join(tr.dataset_ids),
        exact_terminations=True,
    )


def _all_local(datasets: list[str]) -> bool:
    try:
        from potentials.minari_io import is_local
    except ImportError:  # no minari installed: nothing is local
        return False
    return bool(datasets) and all(is_local(d) for d in datasets)


def eval_data(
    meta: CheckpointMetadata,
    mode: str = "auto",
    max_states: int = MAX_STATES,
    cache: dict | None = None,
) -> EvalData | None:
    """The data ``meta``'s checkpoint is judged on under ``mode`` (:data:`DATA_MODES`);
    None when there is none (``none``, or no sample of its datasets in this checkout).
    ``cache`` (a dict the caller keeps) saves reloading Minari data for the next call.

    Raises:
        UserError: an unknown ``mode``; ``minari`` and a dataset is not local; data whose
            observations are not the task's.
    """
    if mode not in DATA_MODES:
        raise UserError(
            f"unknown data source {mode!r}; use one of {', '.join(DATA_MODES)} "
            "(auto: the Minari datasets when local, else the committed sample)."
        )
    if mode == "none":
        return None
    if mode == "minari" or (mode == "auto" and _all_local(meta.datasets)):
        return minari_data(meta, max_states, cache)
    sample = committed_sample(meta.base_id, meta.datasets)
    return sample_data(meta, sample) if sample is not None else None
