"""The packaged potentials: each loads through gym.make and steps; the causal ones are upper
bounds on a committed sample of their training data (``tests/data/<task>_sample.npz``,
``<task>_sample_v<N>.npz`` for a later data version: ``committed_sample``)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import confounded_envs
from confounded_envs.checkpoints import load_checkpoint
from confounded_envs.masks import Mask
from confounded_envs.potential import MLPPotential
from confounded_envs.registry import package_registry

ENTRIES = sorted(package_registry().checkpoints)


def test_headline_setting_has_all_three_potentials():
    assert {m for e, m in ENTRIES if e == "ConfoundedHopper-v5-mask2"} == {"causal", "cql", "trex"}


@pytest.mark.parametrize("env_id, method", ENTRIES)
def test_registered_potential_loads_steps_and_is_small(env_id, method):
    entry = package_registry().checkpoints[(env_id, method)]
    assert entry.path.stat().st_size < 1_000_000
    env = gym.make(env_id, shaping=method)
    _, info = env.reset(seed=0)
    assert np.isfinite(info["potential"])
    for _ in range(20):
        _, r, term, trunc, info = env.step(env.action_space.sample())
        assert np.isfinite(info["potential"]) and np.isfinite(r)
        if term or trunc:
            env.reset()


def _sample_for(env_id: str, method: str = "causal"):
    """The committed sample of the data version the packaged checkpoint was fitted on."""
    from potentials.evaluation_data import committed_sample

    meta = load_checkpoint(package_registry().checkpoints[(env_id, method)].path).metadata
    path = committed_sample(meta.base_id, meta.datasets)
    return np.load(path) if path is not None else None


CAUSAL = [e for e, m in ENTRIES if m == "causal"]


@pytest.mark.parametrize("env_id", CAUSAL)
def test_causal_potential_upper_bounds_the_data_return_to_go(env_id):
    data = _sample_for(env_id)
    if data is None:
        pytest.fail(f"no committed data sample for {env_id}: run scripts/make_test_sample.py")
    ckpt = load_checkpoint(package_registry().checkpoints[(env_id, "causal")].path)
    meta = ckpt.metadata
    mask = Mask.create(meta.mask, obs_dim=meta.base_obs_dim)
    phi = MLPPotential(ckpt)(mask.split(data["obs"])[0])
    g = float(data["gamma"])
    m, s = meta.reward_normalisation["mean"], meta.reward_normalisation["std"]
    rtg = (data["rtg"] - m * (1 - g ** data["remaining"]) / (1 - g)) / s
    share = float((phi >= rtg).mean())
    print(f"{env_id}: potential >= normalised return-to-go on {100 * share:.1f}% of states")
    assert share >= 0.9
    # No ranking of levels is asserted: the bound credits the road not taken with the
    # best reward, so states where the behaviour policy was unsure (often the simple
    # level's) can get a higher bound than expert states; docs/checkpoints.md reports it.


def test_adroit_has_no_checkpoint_and_says_how_to_make_one():
    with pytest.raises(ValueError, match="D4RL/relocate/human-v2"):
        gym.make("ConfoundedAdroitHandRelocate-v1-mask36", shaping="cql")
    assert not [e for e, _ in ENTRIES if "Adroit" in e]
    assert confounded_envs.ENV_IDS  # registration ran


# docs/checkpoints.md (the report on the committed samples) is kept in sync by
# tests/potentials/test_informativeness.py.


@pytest.mark.parametrize("env_id", CAUSAL)
def test_causal_phi_mean_is_the_mean_potential_on_the_committed_sample(env_id):
    """The constant of shaping="constant", as scripts/add_phi_mean.py recorded it."""
    from potentials.evaluation_data import committed_sample, sample_label

    ckpt = load_checkpoint(package_registry().checkpoints[(env_id, "causal")].path)
    meta = ckpt.metadata
    sample = committed_sample(meta.base_id, meta.datasets)  # its own data version's
    assert sample is not None and meta.phi_mean_data == sample_label(sample)
    obs = np.load(sample)["obs"]
    phi = MLPPotential(ckpt)(Mask.create(meta.mask, obs_dim=meta.base_obs_dim).split(obs)[0])
    assert meta.phi_mean == pytest.approx(float(np.mean(phi.astype(np.float64))), rel=1e-9)
    env = gym.make(env_id, shaping="constant")
    assert env.reset(seed=0)[1]["potential"] == meta.phi_mean
