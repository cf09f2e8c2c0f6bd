"""``VectorMaskObservation``: the batched twin of :class:`MaskObservation`."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
from gymnasium.spaces import Box
from gymnasium.vector import VectorEnv, VectorObservationWrapper

from confounded_envs.masks import Mask
from confounded_envs.wrappers.mask_observation import masked_box

__all__ = ["VectorMaskObservation"]


class VectorMaskObservation(VectorObservationWrapper):
    """Drop the masked dims from a vector env's observations (last axis).

    ``info["hidden_obs"]`` holds the hidden dims of every sub-env, shape
    ``(num_envs, len(mask))``. Like Gymnasium's vector observation wrappers it
    supports the ``NEXT_STEP`` and ``DISABLED`` autoreset modes.

    Example:
        >>> import gymnasium as gym
        >>> envs = VectorMaskObservation(gym.make_vec("Hopper-v5", num_envs=2), mask=[2])
        >>> envs.single_observation_space.shape
        (10,)
    """

    def __init__(self, env: VectorEnv, mask: Iterable[int]):
        super().__init__(env)
        base = env.single_observation_space
        if not isinstance(base, Box) or len(base.shape) != 1:
            raise ValueError(f"VectorMaskObservation needs a 1-D Box space, got {base}")
        self.mask = Mask.create(mask, obs_dim=base.shape[0])
        self.single_observation_space = masked_box(base, self.mask)
        self.observation_space = Box(
            low=env.observation_space.low[:, self.mask.visible],
            high=env.observation_space.high[:, self.mask.visible],
            dtype=base.dtype,
        )

    def observations(self, observations: np.ndarray) -> np.ndarray:
        return observations[:, self.mask.visible]

    def _hide(self, obs: np.ndarray, info: dict[str, Any]) -> dict[str, Any]:
        info["hidden_obs"] = obs[:, self.mask.hidden]
        info["_hidden_obs"] = np.ones(self.num_envs, dtype=bool)
        return info

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        return self.observations(obs), self._hide(obs, info)

    def step(self, actions: Any) -> tuple[np.ndarray, Any, Any, Any, dict[str, Any]]:
        obs, rew, term, trunc, info = self.env.step(actions)
        return self.observations(obs), rew, term, trunc, self._hide(obs, info)
