"""``VectorTrueReturnInfo``: the batched twin of ``TrueReturnInfo``, and the per-row
return bookkeeping it shares with ``VectorPotentialShapedReward``."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper

__all__ = ["EpisodeReturns", "VectorTrueReturnInfo"]


class EpisodeReturns:
    """Each sub-env's true return since its reset, under the vector env's autoreset mode.

    :meth:`step` gives what ``info["original_return"]`` reports: the running total, the
    episode's total on the step where it ends, and (``NEXT_STEP``) 0 on the step that
    only resets the sub-env; under ``SAME_STEP`` a finished row starts at 0 next step.
    """

    def __init__(self, num_envs: int, mode: AutoresetMode):
        self.mode = mode
        self.total = np.zeros(num_envs)
        self._just_done = np.zeros(num_envs, dtype=bool)

    def reset(self, rows: np.ndarray) -> None:
        self.total[rows] = 0.0
        self._just_done[rows] = False

    def step(self, reward: Any, done: np.ndarray) -> np.ndarray:
        if self.mode == AutoresetMode.NEXT_STEP:
            self.total[self._just_done] = 0.0
            self._just_done = done.copy()
        self.total += np.asarray(reward, dtype=np.float64)
        out = self.total.copy()
        if self.mode == AutoresetMode.SAME_STEP:
            self.total[done] = 0.0
        return out


class VectorTrueReturnInfo(VectorWrapper, gym.utils.RecordConstructorArgs):
    """Batched twin of :class:`~confounded_envs.wrappers.true_return.TrueReturnInfo`:
    ``info["original_reward"]`` and ``info["original_return"]`` per sub-env (with their
    ``_key`` masks), as :class:`VectorPotentialShapedReward` reports them, for every
    autoreset mode. Rewards pass unchanged.

    Example:
        >>> import gymnasium as gym
        >>> envs = VectorTrueReturnInfo(gym.make_vec("Pendulum-v1", 2))
        >>> _ = envs.reset(seed=0)
        >>> _, r, *_, info = envs.step(envs.action_space.sample())
        >>> bool(np.allclose(info["original_return"], r))
        True
    """

    def __init__(self, env: VectorEnv):
        gym.utils.RecordConstructorArgs.__init__(self)
        VectorWrapper.__init__(self, env)
        mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        self._returns = EpisodeReturns(self.num_envs, AutoresetMode(mode))
        self._all = np.ones(self.num_envs, dtype=bool)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        reset_mask = (options or {}).get("reset_mask")  # read first: vector envs pop it
        obs, info = self.env.reset(seed=seed, options=options)
        rows = self._all if reset_mask is None else np.array(reset_mask, dtype=bool)
        self._returns.reset(rows)
        info["original_return"] = self._returns.total.copy()
        info["_original_return"] = self._all
        return obs, info

    def step(self, actions: Any) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        obs, reward, term, trunc, info = self.env.step(actions)
        info["original_return"] = self._returns.step(reward, term | trunc)
        info["original_reward"] = np.asarray(reward).copy()
        info["_original_reward"] = info["_original_return"] = self._all
        return obs, reward, term, trunc, info
