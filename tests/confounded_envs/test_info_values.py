"""The shaping wrapper's info values: numpy scalars that array-minded clients read."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import confounded_envs  # noqa: F401
from confounded_envs.wrappers import PotentialShapedReward

KEYS = ("original_reward", "shaping_reward", "potential", "original_return")


def _phi(obs):
    return 10.0 * obs[0]


def test_info_values_are_float64_scalars_on_reset_and_step():
    env = PotentialShapedReward(gym.make("Hopper-v5", max_episode_steps=20), _phi, beta=0.5)
    _, info = env.reset(seed=0)
    for key in ("potential", "original_return"):
        assert type(info[key]) is np.float64, key
    _, r, *_, info = env.step(env.action_space.sample())
    for key in KEYS:
        assert type(info[key]) is np.float64, key
        assert isinstance(info[key], float)  # still a float for json, SB3's Monitor, etc.
    assert r == pytest.approx(info["original_reward"] + info["shaping_reward"])


def test_torchrl_default_info_dict_reader_reads_the_shaping_keys():
    torchrl_gym = pytest.importorskip("torchrl.envs", reason="torchrl is in the dev extra")
    from torchrl.envs.gym_like import default_info_dict_reader

    env = torchrl_gym.GymWrapper(gym.make("ConfoundedHopper-v5-mask2", shaping="constant"))
    env.set_info_dict_reader(default_info_dict_reader(list(KEYS)))
    env.set_seed(0)
    td = env.rollout(5)
    nxt = td["next"]
    reward = nxt["reward"].squeeze(-1).double()
    # The reader's values are the wrapper's: the shaped reward is their sum.
    true, shaping = nxt["original_reward"].double(), nxt["shaping_reward"].double()
    np.testing.assert_allclose(reward.numpy(), (true + shaping).numpy(), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(
        nxt["original_return"].double().numpy(), true.cumsum(0).numpy(), rtol=1e-5, atol=1e-4
    )
