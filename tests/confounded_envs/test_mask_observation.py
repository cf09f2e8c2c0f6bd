"""MaskObservation and its vector twin: the removed dims, spaces, determinism, env checkers."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import confounded_envs
from confounded_envs import MaskObservation, VectorMaskObservation

ALL_IDS = confounded_envs.ENV_IDS


def _rollout(env_id, seed, steps=50):
    env = gym.make(env_id)
    env.action_space.seed(seed)
    obs, info = env.reset(seed=seed)
    out = [(obs, info["hidden_obs"])]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert obs in env.observation_space
        out.append((obs, info["hidden_obs"], r))
        if term or trunc:
            obs, info = env.reset()
    return out


def test_mask_drops_exactly_the_hidden_dims():
    base = gym.make("Hopper-v5")
    masked = gym.make("ConfoundedHopper-v5-mask5_6")
    b, _ = base.reset(seed=3)
    m, info = masked.reset(seed=3)
    np.testing.assert_array_equal(m, np.delete(b, [5, 6]))
    np.testing.assert_array_equal(info["hidden_obs"], b[[5, 6]])
    a = base.action_space.sample()
    b, rb, *_ = base.step(a)
    m, rm, *_, info = masked.step(a)
    np.testing.assert_array_equal(m, np.delete(b, [5, 6]))
    np.testing.assert_array_equal(info["hidden_obs"], b[[5, 6]])
    assert rb == rm


def test_observation_space_from_base_bounds_and_dtype():
    base = gym.spaces.Box(low=np.arange(5.0), high=np.arange(5.0) + 10, dtype=np.float32)

    class Dummy(gym.Env):
        observation_space = base
        action_space = gym.spaces.Discrete(2)

        def reset(self, *, seed=None, options=None):
            return base.low.copy(), {}

    env = MaskObservation(Dummy(), mask=[1, 3])
    assert env.observation_space.dtype == np.float32
    np.testing.assert_array_equal(env.observation_space.low, [0, 2, 4])
    np.testing.assert_array_equal(env.observation_space.high, [10, 12, 14])


# The checked object is the wrapped env a user gets (the masking is what we ship),
# so Gymnasium's "different from the unwrapped version" warning is expected.
@pytest.mark.filterwarnings("ignore:.*different from the unwrapped")
@pytest.mark.parametrize("env_id", ALL_IDS)
def test_every_id_passes_gymnasium_and_sb3_checks(env_id):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    gym_check_env(gym.make(env_id), skip_render_check=True)
    sb3_check_env(gym.make(env_id), warn=False)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_seeded_rollouts_identical_and_in_space(env_id):
    first, second = _rollout(env_id, 7), _rollout(env_id, 7)
    for a, b in zip(first, second, strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)


def test_vector_mask_matches_single():
    vec = VectorMaskObservation(gym.make_vec("Hopper-v5", num_envs=3), mask=[2])
    singles = [gym.make("ConfoundedHopper-v5-mask2") for _ in range(3)]
    obs, info = vec.reset(seed=[0, 1, 2])
    for i, e in enumerate(singles):
        o, inf = e.reset(seed=i)
        np.testing.assert_array_equal(obs[i], o)
        np.testing.assert_array_equal(info["hidden_obs"][i], inf["hidden_obs"])
    acts = vec.action_space.sample()
    obs, *_ = vec.step(acts)
    for i, e in enumerate(singles):
        np.testing.assert_array_equal(obs[i], e.step(acts[i])[0])
    assert vec.single_observation_space.shape == (10,)
    assert vec.observation_space.shape == (3, 10)


def test_wrapper_rejects_bad_mask_with_range():
    with pytest.raises(ValueError, match=r"0\.\.10"):
        MaskObservation(gym.make("Hopper-v5"), mask=[12])
    with pytest.raises(ValueError, match="1-D Box"):
        MaskObservation(gym.make("FrozenLake-v1"), mask=[0])


def test_wrappers_reset_with_gymnasiums_keyword_only_signature():
    import inspect

    from confounded_envs.wrappers import PotentialShapedReward
    from confounded_envs.wrappers.vector import VectorMaskObservation, VectorPotentialShapedReward

    for cls in (MaskObservation, PotentialShapedReward, VectorMaskObservation,
                VectorPotentialShapedReward):  # fmt: skip
        params = inspect.signature(cls.reset).parameters
        assert list(params) == ["self", "seed", "options"], cls
        assert all(params[p].kind is inspect.Parameter.KEYWORD_ONLY for p in ("seed", "options"))
