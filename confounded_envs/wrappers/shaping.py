"""``PotentialShapedReward``: potential-based reward shaping (PBRS) of a single env."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.core import ActType

from confounded_envs.errors import UserError
from confounded_envs.potential import Potential, PotentialLike, as_potential
from confounded_envs.wrappers.mask_observation import env_name

__all__ = ["PotentialShapedReward", "NonFinitePotentialError", "check_pbrs_args"]


class NonFinitePotentialError(UserError):
    """The potential gave NaN or inf: the shaped reward would be NaN from here on."""


def check_pbrs_args(beta: Any, gamma: Any) -> tuple[float, float]:
    """``(beta, gamma)`` as floats; beta must be finite and gamma in [0, 1].

    Raises:
        UserError: naming the argument (``beta`` / ``gamma_pbrs``) and its valid range.
    """
    try:
        b, g = float(beta), float(gamma)
    except (TypeError, ValueError):
        raise UserError(
            f"beta and gamma_pbrs must be numbers, got beta={beta!r}, gamma_pbrs={gamma!r}."
        ) from None
    if not math.isfinite(b):
        raise UserError(f"beta (the PBRS scale) must be a finite number, got {beta!r}.")
    if not 0.0 <= g <= 1.0:
        raise UserError(
            f"gamma_pbrs (the PBRS discount) must be in [0, 1], got {gamma!r}; "
            "use the learner's discount or 1.0 (the paper's)."
        )
    return b, g


def non_finite_error(env_id: str, step: int, obs: np.ndarray, phi: float) -> UserError:
    """The error for a NaN/inf potential, shared by the single and vector wrappers."""
    # One line, however long the observation: the message must stay one line.
    shown = np.array2string(np.asarray(obs), precision=4, threshold=20, max_line_width=10**6)
    return NonFinitePotentialError(
        f"{env_id}: the shaping potential is {phi} at step {step} (0 = reset) for observation "
        f"{shown}; a potential must be finite (check the shaping callable, or the checkpoint's "
        "obs_std/weights, or a NaN in the observation)."
    )


class PotentialShapedReward(
    gym.Wrapper[np.ndarray, ActType, np.ndarray, ActType], gym.utils.RecordConstructorArgs
):
    """Add ``beta * (gamma * phi(s') - phi(s))`` to the reward (Ng et al., 1999).

    ``phi`` sees the observation this wrapper receives (for confounded envs,
    the masked one). It is evaluated once per step: ``phi(s')`` of one step is
    reused as ``phi(s)`` of the next. A NaN or inf potential raises
    :class:`NonFinitePotentialError` (naming the env, the step and the observation)
    instead of turning every later reward into NaN.

    ``info["original_reward"]`` keeps the environment's reward and
    ``info["shaping_reward"]`` the added term, so a learner trained on the
    shaped reward can still log the true return; ``info["potential"]`` is
    ``phi`` of the returned observation (0 after termination). These info values are
    ``np.float64`` scalars (a ``float`` subclass with a ``dtype``, which TorchRL's
    ``default_info_dict_reader`` needs). ``info["original_return"]`` is the true return
    of the episode so far: on the step that ends it, the episode's true total.
    Episode-statistics tools (``RecordEpisodeStatistics``, SB3's ``Monitor``) sum the
    *shaped* reward; log this key beside them
    (``Monitor(env, info_keywords=("original_return",))``).

    Args:
        env: the env to shape.
        potential: a :class:`~confounded_envs.potential.Potential`, a checkpoint or a
            scalar callable ``obs -> float``.
        beta: the shaping scale (finite).
        gamma: the PBRS discount, in [0, 1].
        env_id: the ID named in error messages (default: the env's spec ID).

    Example:
        >>> import gymnasium as gym
        >>> env = PotentialShapedReward(gym.make("Hopper-v5"), lambda o: o[0], beta=0.1)
        >>> _ = env.reset(seed=0)
        >>> _, r, *_, info = env.step(env.action_space.sample())
        >>> bool(np.isclose(r, info["original_reward"] + info["shaping_reward"]))
        True
    """

    def __init__(
        self,
        env: gym.Env[np.ndarray, ActType],
        potential: PotentialLike,
        beta: float = 1.0,
        gamma: float = 1.0,
        env_id: str | None = None,
    ):
        gym.utils.RecordConstructorArgs.__init__(self, beta=beta, gamma=gamma, env_id=env_id)
        gym.Wrapper.__init__(self, env)
        self.potential: Potential = as_potential(potential)
        self.beta, self.gamma = check_pbrs_args(beta, gamma)
        self.env_id = env_id or env_name(env)
        self._phi = 0.0
        self._t = 0  # steps since reset, for the error message
        self._return = 0.0  # the true return since reset
        # Potentials that can score one row directly skip the batch round trip.
        self._row = getattr(self.potential, "row", None)

    def _phi_of(self, obs: np.ndarray) -> float:
        phi = self._row(obs) if self._row is not None else float(self.potential(obs[None])[0])
        if not math.isfinite(phi):
            raise non_finite_error(self.env_id, self._t, obs, phi)
        return phi

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._t = 0
        self._return = 0.0
        self._phi = self._phi_of(obs)
        # NOTE: numpy scalars, not Python floats: TorchRL's info reader reads
        # ``.dtype``, and np.float64 is still a float for every other client.
        info["potential"] = np.float64(self._phi)
        info["original_return"] = np.float64(self._return)
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._t += 1
        # NOTE: a terminal state's potential is 0: no return follows it, and a
        # non-zero phi(s_T) would change which policies are optimal. A truncated
        # episode would have gone on, so its last state keeps its real potential.
        phi_next = 0.0 if terminated else self._phi_of(obs)
        shaping = self.beta * (self.gamma * phi_next - self._phi)
        self._phi = phi_next
        self._return += float(reward)
        info["original_reward"] = np.float64(reward)
        info["shaping_reward"] = np.float64(shaping)
        info["potential"] = np.float64(phi_next)
        info["original_return"] = np.float64(self._return)
        return obs, float(reward) + shaping, terminated, truncated, info
