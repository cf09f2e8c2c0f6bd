"""``PotentialShapedReward``: potential-based reward shaping (PBRS) of a single env."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from confounded_envs.potential import Potential, as_potential

__all__ = ["PotentialShapedReward"]


class PotentialShapedReward(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Add ``beta * (gamma * phi(s') - phi(s))`` to the reward (Ng et al., 1999).

    ``phi`` sees the observation this wrapper receives (for confounded envs,
    the masked one). It is evaluated once per step: ``phi(s')`` of one step is
    reused as ``phi(s)`` of the next.

    ``info["original_reward"]`` keeps the environment's reward and
    ``info["shaping_reward"]`` the added term, so a learner trained on the
    shaped reward can still log the true return; ``info["potential"]`` is
    ``phi`` of the returned observation (0 after termination).

    Example:
        >>> import gymnasium as gym
        >>> env = PotentialShapedReward(gym.make("Hopper-v5"), lambda o: o[0], beta=0.1)
        >>> _ = env.reset(seed=0)
        >>> _, r, *_, info = env.step(env.action_space.sample())
        >>> bool(np.isclose(r, info["original_reward"] + info["shaping_reward"]))
        True
    """

    def __init__(self, env: gym.Env, potential: Any, beta: float = 1.0, gamma: float = 1.0):
        gym.utils.RecordConstructorArgs.__init__(self, beta=beta, gamma=gamma)
        gym.Wrapper.__init__(self, env)
        self.potential: Potential = as_potential(potential)
        self.beta = float(beta)
        self.gamma = float(gamma)
        self._phi = 0.0
        # Potentials that can score one row directly skip the batch round trip.
        self._row = getattr(self.potential, "row", None)

    def _phi_of(self, obs: np.ndarray) -> float:
        if self._row is not None:
            return self._row(obs)
        return float(self.potential(obs[None])[0])

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._phi = self._phi_of(obs)
        info["potential"] = self._phi
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        # NOTE: a terminal state's potential is 0: no return follows it, and a
        # non-zero phi(s_T) would change which policies are optimal. A truncated
        # episode would have gone on, so its last state keeps its real potential.
        phi_next = 0.0 if terminated else self._phi_of(obs)
        shaping = self.beta * (self.gamma * phi_next - self._phi)
        self._phi = phi_next
        info["original_reward"] = reward
        info["shaping_reward"] = shaping
        info["potential"] = phi_next
        return obs, reward + shaping, terminated, truncated, info
