"""``MaskObservation``: hide observation dims from the agent, keep them in ``info``."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.core import ActType
from gymnasium.spaces import Box

from confounded_envs.errors import UserError
from confounded_envs.masks import Mask

__all__ = ["MaskObservation", "box_1d", "env_name", "masked_box"]


def box_1d(space: gym.Space, owner: str) -> Box:
    """``space`` itself if it is a 1-D ``Box``; the one check of what can be masked.

    Args:
        space: an observation space.
        owner: what the space belongs to, for the message (e.g. ``"Hopper-v5"``).

    Raises:
        UserError: the space is not a 1-D Box (a Discrete, Tuple, Dict or image space).

    Example:
        >>> box_1d(gym.spaces.Discrete(3), "FrozenLake-v1")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        confounded_envs.errors.UserError: FrozenLake-v1 has observation space Discrete(3), ...
    """
    if not isinstance(space, Box) or len(space.shape) != 1:
        raise UserError(
            f"{owner} has observation space {space}, but masking needs a 1-D Box (a flat "
            "vector of numbers); flatten it first (e.g. gymnasium.wrappers.FlattenObservation) "
            "or pick a task with vector observations."
        )
    return space


def masked_box(space: Box, mask: Mask) -> Box:
    """The visible part of a 1-D ``Box``, with the base space's bounds and dtype."""
    return Box(low=space.low[mask.visible], high=space.high[mask.visible], dtype=space.dtype)


class MaskObservation(
    gym.ObservationWrapper[np.ndarray, ActType, np.ndarray], gym.utils.RecordConstructorArgs
):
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

    def __init__(self, env: gym.Env[np.ndarray, ActType], mask: Iterable[int]):
        gym.utils.RecordConstructorArgs.__init__(self, mask=list(mask))
        gym.ObservationWrapper.__init__(self, env)
        base = box_1d(env.observation_space, env_name(env))
        self.mask = Mask.create(mask, obs_dim=base.shape[0])
        self.observation_space = masked_box(base, self.mask)
        self._visible = self.mask.visible
        self._hidden = self.mask.hidden

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return observation[self._visible]

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        info["hidden_obs"] = obs[self._hidden]
        return obs[self._visible], info

    def step(self, action: Any) -> tuple[np.ndarray, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["hidden_obs"] = obs[self._hidden]
        return obs[self._visible], reward, terminated, truncated, info


def env_name(env: gym.Env | gym.vector.VectorEnv) -> str:
    """The env's ID when it has a spec, else its class name (for messages); single and
    vector envs alike (the one owner of this rule)."""
    spec = env.spec
    return spec.id if spec is not None else type(env.unwrapped).__name__
