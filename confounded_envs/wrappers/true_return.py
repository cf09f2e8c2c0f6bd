"""``TrueReturnInfo``: the true reward and return in ``info``, on an env that is not shaped.

A shaped confounded env reports ``info["original_reward"]`` and
``info["original_return"]`` (its shaping wrapper does); an unshaped one reports the same
two keys through this wrapper, so a logger set up for them (SB3's
``Monitor(env, info_keywords=("original_return",))``, rl-zoo3's ``monitor_kwargs``)
works on both the shaped training env and the unshaped evaluation env.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium.core import ActType, ObsType

__all__ = ["TrueReturnInfo"]


class TrueReturnInfo(
    gym.Wrapper[ObsType, ActType, ObsType, ActType], gym.utils.RecordConstructorArgs
):
    """Adds ``info["original_reward"]`` (the step's reward) and ``info["original_return"]``
    (the return since reset; 0 in ``reset``'s info), as ``np.float64``, as
    :class:`~confounded_envs.wrappers.PotentialShapedReward` does. Rewards pass unchanged.

    Example:
        >>> import gymnasium as gym
        >>> env = TrueReturnInfo(gym.make("Pendulum-v1"))
        >>> _, info = env.reset(seed=0)
        >>> float(info["original_return"])
        0.0
        >>> _, r, *_, info = env.step(env.action_space.sample())
        >>> bool(info["original_reward"] == r == info["original_return"])
        True
    """

    def __init__(self, env: gym.Env[ObsType, ActType]):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        self._return = 0.0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsType, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._return = 0.0
        info["original_return"] = np.float64(0.0)
        return obs, info

    def step(self, action: ActType) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._return += float(reward)
        info["original_reward"] = np.float64(reward)
        info["original_return"] = np.float64(self._return)
        return obs, reward, terminated, truncated, info
