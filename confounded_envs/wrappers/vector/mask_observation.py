"""``VectorMaskObservation``: the batched twin of :class:`MaskObservation`."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
from gymnasium.spaces import Box
from gymnasium.vector import VectorEnv, VectorObservationWrapper

from confounded_envs.masks import Mask
from confounded_envs.wrappers.mask_observation import box_1d, env_name, masked_box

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
        base = box_1d(env.single_observation_space, _name(env))
        self.mask = Mask.create(mask, obs_dim=base.shape[0])
        self.single_observation_space = masked_box(base, self.mask)
        # The batched space is the single one stacked, so it is a (num_envs, dim) Box.
        batched = env.observation_space
        assert isinstance(batched, Box)
        self.observation_space = Box(
            low=batched.low[:, self.mask.visible],
            high=batched.high[:, self.mask.visible],
            dtype=base.dtype,
        )

    def observations(self, observations: np.ndarray) -> np.ndarray:
        return observations[:, self.mask.visible]

    def _hide(self, obs: np.ndarray, info: dict[str, Any]) -> dict[str, Any]:
        info["hidden_obs"] = obs[:, self.mask.hidden]
        info["_hidden_obs"] = np.ones(self.num_envs, dtype=bool)
        return info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        return self.observations(obs), self._hide(obs, info)

    def step(self, actions: Any) -> tuple[np.ndarray, Any, Any, Any, dict[str, Any]]:
        obs, rew, term, trunc, info = self.env.step(actions)
        return self.observations(obs), rew, term, trunc, self._hide(obs, info)


def _name(env: VectorEnv) -> str:
    return f"vector env {env_name(env)}"
