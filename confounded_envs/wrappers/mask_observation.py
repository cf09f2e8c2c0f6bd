"""``MaskObservation``: hide observation dims from the agent, keep them in ``info``."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.spaces import Box

from confounded_envs.masks import Mask

__all__ = ["MaskObservation", "masked_box"]


def masked_box(space: gym.Space, mask: Mask) -> Box:
    """The visible part of a 1-D ``Box``, with the base space's bounds and dtype."""
    if not isinstance(space, Box) or len(space.shape) != 1:
        raise ValueError(f"masking needs a 1-D Box observation space, got {space}")
    return Box(low=space.low[mask.visible], high=space.high[mask.visible], dtype=space.dtype)


class MaskObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Drop the masked dims from the observation; report them in ``info["hidden_obs"]``.

    The hidden dims are the confounders: the offline behaviour policy saw them,
    the online agent does not. They stay available in ``info`` so that a user
    can study them or collect privileged data.

    Example:
        >>> import gymnasium as gym
        >>> env = MaskObservation(gym.make("Hopper-v5"), mask=[2])
        >>> env.observation_space.shape
        (10,)
        >>> obs, info = env.reset(seed=0)
        >>> info["hidden_obs"].shape
        (1,)
    """

    def __init__(self, env: gym.Env, mask: Iterable[int]):
        gym.utils.RecordConstructorArgs.__init__(self, mask=list(mask))
        gym.ObservationWrapper.__init__(self, env)
        base = env.observation_space
        if not isinstance(base, Box) or len(base.shape) != 1:
            raise ValueError(f"MaskObservation needs a 1-D Box observation space, got {base}")
        self.mask = Mask.create(mask, obs_dim=base.shape[0])
        self.observation_space = masked_box(base, self.mask)
        self._visible = self.mask.visible
        self._hidden = self.mask.hidden

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return observation[self._visible]

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        info["hidden_obs"] = obs[self._hidden]
        return obs[self._visible], info

    def step(self, action: Any) -> tuple[np.ndarray, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["hidden_obs"] = obs[self._hidden]
        return obs[self._visible], reward, terminated, truncated, info
