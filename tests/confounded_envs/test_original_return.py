"""info["original_return"]: the true return through the episode-statistics tools."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers import RecordEpisodeStatistics
from gymnasium.wrappers.vector import RecordEpisodeStatistics as VectorRecordEpisodeStatistics

import confounded_envs  # noqa: F401
from confounded_envs.wrappers import PotentialShapedReward
from confounded_envs.wrappers.vector import VectorPotentialShapedReward, VectorTrueReturnInfo


def _phi(obs):
    return 10.0 * obs[0]  # height-like: large enough that shaped and true returns differ


def _episode(env: gym.Env, seed: int = 0):
    env.reset(seed=seed)
    env.action_space.seed(seed)
    true = shaped = 0.0
    while True:
        _, r, term, trunc, info = env.step(env.action_space.sample())
        true += info["original_reward"]
        shaped += r
        assert info["original_return"] == pytest.approx(true)
        if term or trunc:
            return true, shaped, info


def test_original_return_is_the_true_total_where_episode_statistics_log_the_shaped_one():
    env = RecordEpisodeStatistics(
        PotentialShapedReward(gym.make("Hopper-v5", max_episode_steps=40), _phi, beta=1.0)
    )
    true, shaped, info = _episode(env)
    assert info["original_return"] == pytest.approx(true)
    assert info["episode"]["r"] == pytest.approx(shaped)  # the pitfall the key exists for
    assert abs(shaped - true) > 1e-3
    _, info = env.reset(seed=1)
    assert info["original_return"] == 0.0


def test_sb3_monitor_logs_the_true_return_with_info_keywords():
    from stable_baselines3.common.monitor import Monitor

    env = Monitor(
        PotentialShapedReward(gym.make("Hopper-v5", max_episode_steps=40), _phi),
        info_keywords=("original_return",),
    )
    true, shaped, info = _episode(env)
    assert info["episode"]["original_return"] == pytest.approx(true)
    assert info["episode"]["r"] == pytest.approx(shaped, abs=1e-5)  # Monitor rounds


def test_an_unshaped_confounded_env_reports_the_same_keys_so_one_monitor_fits_both():
    """rl-zoo3 gives the training env's monitor_kwargs to the unshaped eval env too."""
    from stable_baselines3.common.monitor import Monitor

    for shaping in (None, "causal"):
        env = Monitor(
            gym.make("ConfoundedHopper-v5-mask2", shaping=shaping, max_episode_steps=40),
            info_keywords=("original_return",),
        )
        true, shaped, info = _episode(env)
        assert info["episode"]["original_return"] == pytest.approx(true)
        if shaping is None:
            assert shaped == pytest.approx(true)  # no shaping: the reward is the true one


_WRAPS = {
    "shaped": lambda envs: VectorPotentialShapedReward(envs, _phi),
    "unshaped": VectorTrueReturnInfo,
}


@pytest.mark.parametrize("wrap", list(_WRAPS))
@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_original_return_per_row_and_its_restart(mode, wrap):
    envs = gym.make_vec(
        "Hopper-v5", 3, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode},
        max_episode_steps=25,
    )  # fmt: skip
    envs = VectorRecordEpisodeStatistics(_WRAPS[wrap](envs))
    _, info = envs.reset(seed=0)
    np.testing.assert_array_equal(info["original_return"], 0.0)
    envs.action_space.seed(0)
    running, just_done, ended = np.zeros(3), np.zeros(3, bool), 0
    for _ in range(80):
        _, _, term, trunc, info = envs.step(envs.action_space.sample())
        if mode == AutoresetMode.NEXT_STEP:
            running[just_done] = 0.0
        running += info["original_reward"]
        np.testing.assert_allclose(info["original_return"], running)
        done = term | trunc
        if mode == AutoresetMode.NEXT_STEP:
            np.testing.assert_array_equal(info["original_return"][just_done], 0.0)
            just_done = done
        else:
            running[done] = 0.0
        ended += int(done.sum())
    assert ended >= 6  # several episodes ended in every mode
    envs.close()


def test_the_unshaped_vector_entry_point_reports_the_true_return():
    envs = gym.make_vec("ConfoundedHopper-v5-mask2", 2, vectorization_mode="vector_entry_point")
    _, info = envs.reset(seed=0)
    np.testing.assert_array_equal(info["original_return"], 0.0)
    _, r, *_, info = envs.step(envs.action_space.sample())
    np.testing.assert_allclose(info["original_return"], r)
    np.testing.assert_allclose(info["original_reward"], r)
    envs.close()
