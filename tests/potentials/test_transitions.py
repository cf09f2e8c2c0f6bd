"""potentials.transitions: the one data path (Minari -> masked transitions)."""

from __future__ import annotations

import gymnasium as gym
import minari
import numpy as np
import pytest

import confounded_envs  # noqa: F401
from potentials.minari_io import DatasetNotFoundError, write_dataset
from potentials.transitions import (
    Transitions,
    load_transitions,
    resolve_env,
    transitions_from_arrays,
)

ENV = "ConfoundedHopper-v5-mask5_6"


def _raw(ds_id):
    eps = list(minari.load_dataset(ds_id).iterate_episodes())
    return eps


def _episode(T, obs_dim=11, act_dim=3, seed=0, terminated=True):
    rng = np.random.default_rng(seed)
    return {
        "observations": rng.normal(size=(T + 1, obs_dim)),
        "actions": rng.uniform(-1, 1, size=(T, act_dim)).astype(np.float32),
        "rewards": rng.normal(size=T),
        "terminations": np.r_[np.zeros(T - 1, bool), terminated],
        "truncations": np.r_[np.zeros(T - 1, bool), not terminated],
    }


def test_round_trip_masks_and_keeps_hidden_columns(tiny_dataset):
    tr = load_transitions([tiny_dataset], ENV)
    eps = _raw(tiny_dataset)
    raw_obs = np.concatenate([e.observations[:-1] for e in eps])
    raw_next = np.concatenate([e.observations[1:] for e in eps])
    visible = [d for d in range(11) if d not in (5, 6)]
    assert isinstance(tr, Transitions)
    assert len(tr) == sum(len(e.rewards) for e in eps) == raw_obs.shape[0]
    assert tr.obs.shape == (len(tr), 9) and tr.hidden_obs.shape == (len(tr), 2)
    assert tr.obs.dtype == np.float32 and tr.actions.dtype == np.float32
    np.testing.assert_allclose(tr.obs, raw_obs[:, visible].astype(np.float32))
    np.testing.assert_allclose(tr.hidden_obs, raw_obs[:, [5, 6]].astype(np.float32))
    np.testing.assert_allclose(tr.next_obs, raw_next[:, visible].astype(np.float32))
    np.testing.assert_allclose(tr.next_hidden_obs, raw_next[:, [5, 6]].astype(np.float32))
    assert tr.mask == (5, 6) and tr.base_id == "Hopper-v5" and tr.env_id == ENV
    assert tr.dataset_ids == (tiny_dataset,)
    np.testing.assert_array_equal(tr.action_low, -np.ones(3, np.float32))
    np.testing.assert_array_equal(tr.action_high, np.ones(3, np.float32))


def test_visible_part_is_what_the_confounded_env_shows(tiny_dataset):
    """The first observation of a recorded episode equals the confounded env's reset obs."""
    tr = load_transitions([tiny_dataset], ENV)
    ds = minari.load_dataset(tiny_dataset)
    seeds = [m["seed"] for m in ds.storage.get_episode_metadata(range(2))]
    env = gym.make(ENV)
    for k, seed in enumerate(seeds):
        obs, _ = env.reset(seed=int(seed))
        first = np.flatnonzero(tr.episode == k)[0]
        np.testing.assert_allclose(tr.obs[first], obs.astype(np.float32), rtol=1e-6)


def test_next_obs_chains_within_episodes_and_flags_are_right(tiny_dataset):
    tr = load_transitions([tiny_dataset], ENV)
    eps = _raw(tiny_dataset)
    same = tr.episode[1:] == tr.episode[:-1]
    np.testing.assert_array_equal(tr.next_obs[:-1][same], tr.obs[1:][same])
    np.testing.assert_array_equal(tr.next_hidden_obs[:-1][same], tr.hidden_obs[1:][same])
    # Episode boundaries: ids 0..n-1 in order, lengths as stored.
    assert tr.n_episodes == len(eps)
    np.testing.assert_array_equal(tr.episode_lengths(), [len(e.rewards) for e in eps])
    assert np.all(np.diff(tr.episode) >= 0)
    # Only the last step of an episode ends it; terminated vs truncated as stored.
    last = np.r_[~same, True]
    assert not np.any((tr.terminated | tr.truncated) & ~last)
    np.testing.assert_array_equal(tr.terminated, np.concatenate([e.terminations for e in eps]))
    np.testing.assert_array_equal(tr.truncated, np.concatenate([e.truncations for e in eps]))
    assert np.all((tr.terminated | tr.truncated)[last])
    assert tr.terminated.any() and tr.truncated.any(), "tiny data must have both kinds of ending"
    assert not np.any(tr.terminated & tr.truncated)


def test_episode_returns_and_returns_to_go(tiny_dataset):
    tr = load_transitions([tiny_dataset], ENV)
    eps = _raw(tiny_dataset)
    np.testing.assert_allclose(tr.episode_returns(), [e.rewards.sum() for e in eps], rtol=1e-5)
    starts = np.flatnonzero(np.r_[True, tr.episode[1:] != tr.episode[:-1]])
    np.testing.assert_allclose(tr.returns_to_go(1.0)[starts], tr.episode_returns(), rtol=1e-5)
    np.testing.assert_allclose(tr.returns_to_go(0.0), tr.rewards, rtol=1e-6)
    # Hand-computed: rewards 1, 2, 3 then a new episode with 10, 20.
    a = _episode(3, seed=1)
    a["rewards"] = np.array([1.0, 2.0, 3.0])
    b = _episode(2, seed=2, terminated=False)
    b["rewards"] = np.array([10.0, 20.0])
    t2 = transitions_from_arrays([a, b], ENV)
    np.testing.assert_allclose(t2.returns_to_go(0.5), [1 + 0.5 * 2 + 0.25 * 3, 2 + 1.5, 3, 20, 20])
    np.testing.assert_allclose(t2.episode_returns(), [6.0, 30.0])
    np.testing.assert_array_equal(t2.terminated, [0, 0, 1, 0, 0])
    np.testing.assert_array_equal(t2.truncated, [0, 0, 0, 0, 1])


def test_pooling_offsets_episodes_and_indexes_datasets(tiny_levels):
    tr = load_transitions(tiny_levels, "ConfoundedHopper-v5-mask2")
    counts = [minari.load_dataset(d).total_episodes for d in tiny_levels]
    assert tr.n_episodes == sum(counts)
    np.testing.assert_array_equal(np.unique(tr.episode), np.arange(sum(counts)))
    np.testing.assert_array_equal(np.bincount(tr.episode_dataset()), counts)
    assert tr.dataset_ids == tuple(tiny_levels)
    first = tr.dataset_index == 0
    assert tr.episode[first].max() < tr.episode[~first].min()
    assert len(tr) == sum(minari.load_dataset(d).total_steps for d in tiny_levels)
    # The levels differ in quality (what T-REX-style baselines need).
    rets = tr.episode_returns()
    ds = tr.episode_dataset()
    assert rets[ds == 1].mean() > rets[ds == 0].mean() + 10


def test_transitions_from_arrays_with_episode_dataset():
    eps = [_episode(4, seed=i) for i in range(3)]
    tr = transitions_from_arrays(eps, ENV, dataset_ids=("a", "b"), episode_dataset=[1, 0, 1])
    np.testing.assert_array_equal(tr.dataset_index, np.repeat([1, 0, 1], 4))
    np.testing.assert_array_equal(tr.episode, np.repeat([0, 1, 2], 4))
    assert tr.dataset_ids == ("a", "b")
    np.testing.assert_allclose(tr.hidden_obs[:4], eps[0]["observations"][:-1, [5, 6]], rtol=1e-6)
    with pytest.raises(ValueError, match="episode_dataset"):
        transitions_from_arrays(eps, ENV, dataset_ids=("a",), episode_dataset=[0, 1, 0])


def test_missing_dataset_names_id_path_and_command(minari_tmp):
    with pytest.raises(DatasetNotFoundError) as e:
        load_transitions(["confounded/hopper/expert-v0"], ENV)
    assert isinstance(e.value, FileNotFoundError)
    msg = str(e.value)
    assert "confounded/hopper/expert-v0" in msg and str(minari_tmp) in msg
    assert "python -m potentials.collect --task Hopper-v5 --levels simple,medium,expert" in msg


def test_obs_size_mismatch_is_explained(tiny_dataset):
    with pytest.raises(ValueError) as e:
        load_transitions([tiny_dataset], "ConfoundedWalker2d-v5-mask6")
    msg = str(e.value)
    assert tiny_dataset in msg and "(11,)" in msg and "(17,)" in msg
    assert "ConfoundedWalker2d-v5-mask6" in msg and "Walker2d-v5" in msg
    with pytest.raises(ValueError, match="11-dim observations"):
        transitions_from_arrays([_episode(3)], "ConfoundedWalker2d-v5-mask6")


@pytest.mark.parametrize("field", ["observations", "actions", "rewards"])
def test_nan_or_inf_names_dataset_and_field(minari_tmp, field):
    eps = [_episode(5, seed=i) for i in range(3)]
    eps[1][field] = eps[1][field].copy()
    eps[1][field].flat[2] = np.nan if field != "rewards" else np.inf
    ds_id = f"confounded/hopper/bad-{field}-v0"
    write_dataset(ds_id, eps, "Hopper-v5", algorithm_name="test", description="NaN test")
    with pytest.raises(ValueError) as e:
        load_transitions([ds_id], ENV)
    assert ds_id in str(e.value) and field in str(e.value) and "episode 1" in str(e.value)
    with pytest.raises(ValueError, match=field):
        transitions_from_arrays(eps, ENV)


def test_official_ids_load_when_local(minari_tmp):
    eps = [_episode(6, seed=i) for i in range(2)]
    write_dataset("mujoco/hopper/expert-v0", eps, "Hopper-v5", algorithm_name="t", description="t")
    tr = load_transitions(["mujoco/hopper/expert-v0"], "ConfoundedHopper-v5-mask2")
    assert len(tr) == 12 and tr.obs.shape[1] == 10


def test_unknown_and_non_confounded_env_ids():
    with pytest.raises(ValueError, match="register_confounded"):
        resolve_env("ConfoundedHopper-v5-mask0_9")
    with pytest.raises(ValueError, match="not a confounded env ID"):
        resolve_env("Hopper-v5")
    info = resolve_env("ConfoundedAnt-v5-mask13")
    assert info.mask.obs_dim == 105 and info.mask.dims == (13,) and info.action_low.shape == (8,)


def test_shape_mismatch_within_episode_is_an_error():
    ep = _episode(4)
    ep["observations"] = ep["observations"][:-1]  # T rows instead of T+1
    with pytest.raises(ValueError, match="T\\+1"):
        transitions_from_arrays([ep], ENV)
