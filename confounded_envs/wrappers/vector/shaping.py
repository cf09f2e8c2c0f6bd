"""``VectorPotentialShapedReward``: PBRS for a vector env, one potential call per batch."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper

from confounded_envs.potential import Potential, PotentialLike, as_potential
from confounded_envs.wrappers.mask_observation import env_name
from confounded_envs.wrappers.shaping import check_pbrs_args, non_finite_error
from confounded_envs.wrappers.vector.true_return import EpisodeReturns

__all__ = ["VectorPotentialShapedReward"]


class VectorPotentialShapedReward(VectorWrapper, gym.utils.RecordConstructorArgs):
    """Batched twin of :class:`~confounded_envs.wrappers.PotentialShapedReward`.

    Gives the same rewards as wrapping each sub-env, for every autoreset mode:

    - ``NEXT_STEP`` (Gymnasium's default): the step after an episode ends only
      resets that sub-env; its reward is 0 and its shaping term is 0 too, and
      ``phi`` of the reset observation becomes the next ``phi(s)``.
    - ``SAME_STEP``: the returned observation of a finished sub-env is already
      the reset one; the shaping term uses ``info["final_obs"]`` (0 if terminated).
    - ``DISABLED``: sub-envs are reset by ``reset(options={"reset_mask": ...})``.

    A NaN or inf potential raises
    :class:`~confounded_envs.wrappers.shaping.NonFinitePotentialError`, naming the
    env, the sub-env, its step and its observation, as the single-env wrapper does.

    ``info["original_return"]`` holds each sub-env's true return so far: on the step
    where it terminates or truncates, the episode's total; under ``NEXT_STEP`` it is 0
    again on the step that only resets the sub-env.

    ``original_reward``, ``shaping_reward``, ``potential`` and ``original_return`` are
    arrays over every sub-env on every step (their ``_key`` masks all true), at the top
    level also under ``SAME_STEP``, where Gymnasium's vector ``RecordEpisodeStatistics``
    puts its ``"episode"`` too. A
    ``SyncVectorEnv`` over single-env wrappers gives the same values but masks a
    ``NEXT_STEP`` reset row out (here its reward and shaping are 0) and moves a
    ``SAME_STEP`` finished row's step info into ``info["final_info"]`` (here it stays
    at the top level, beside the reset row's ``potential``).

    Example:
        >>> import gymnasium as gym
        >>> envs = VectorPotentialShapedReward(gym.make_vec("Hopper-v5", 2), lambda o: o[0])
        >>> _ = envs.reset(seed=0)
        >>> _, r, *_, info = envs.step(envs.action_space.sample())
        >>> bool(np.allclose(r, info["original_reward"] + info["shaping_reward"]))
        True
    """

    def __init__(
        self,
        env: VectorEnv,
        potential: PotentialLike,
        beta: float = 1.0,
        gamma: float = 1.0,
        env_id: str | None = None,
    ):
        # As the single-env twin: the scalars are recorded (the potential is not a spec kwarg).
        gym.utils.RecordConstructorArgs.__init__(self, beta=beta, gamma=gamma, env_id=env_id)
        VectorWrapper.__init__(self, env)
        self.potential: Potential = as_potential(potential)
        self.beta, self.gamma = check_pbrs_args(beta, gamma)
        self.env_id = env_id or env_name(env)
        self._t = np.zeros(self.num_envs, dtype=np.int64)  # steps since each row's reset
        self.autoreset_mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        self._phi = np.zeros(self.num_envs)
        self._just_done = np.zeros(self.num_envs, dtype=bool)
        self._returns = EpisodeReturns(self.num_envs, AutoresetMode(self.autoreset_mode))
        self._all = np.ones(self.num_envs, dtype=bool)  # the info "_key" masks: every sub-env

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        # Read the mask first: Gymnasium's vector envs pop it from the options dict.
        reset_mask = (options or {}).get("reset_mask")
        reset_mask = None if reset_mask is None else np.array(reset_mask, dtype=bool)
        obs, info = self.env.reset(seed=seed, options=options)
        rows = np.ones(self.num_envs, dtype=bool) if reset_mask is None else reset_mask
        self._t[rows] = 0
        self._returns.reset(rows)
        phi = self._checked(self.potential(obs), obs, rows)
        if reset_mask is None:
            self._phi = phi
            self._just_done[:] = False
        else:
            self._phi = np.where(reset_mask, phi, self._phi)
            self._just_done &= ~reset_mask
        info["potential"] = self._phi.copy()
        info["original_return"] = self._returns.total.copy()
        info["_original_return"] = self._all
        return obs, info

    def step(self, actions: Any) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        obs, reward, term, trunc, info = self.env.step(actions)
        done = term | trunc
        same_step = self.autoreset_mode == AutoresetMode.SAME_STEP
        # Steps since reset, for error messages: rows that only reset now restart at 0.
        self._t = np.where(self._just_done, 0, self._t + 1) if not same_step else self._t + 1
        if same_step:
            # Finished rows already hold their reset obs; s' is in info["final_obs"].
            phi_final = np.zeros(self.num_envs)
            rows = np.flatnonzero(trunc & ~term)
            if rows.size:
                final = np.stack([info["final_obs"][i] for i in rows])
                phi_final[rows] = self._checked(self.potential(final), final, None, rows)
            self._t[done] = 0
        # A terminal row's phi is unused outside SAME_STEP (its next step is a reset).
        phi_obs = self._checked(self.potential(obs), obs, ~term | same_step)
        # NOTE: phi of a terminal state is 0 (see the single-env wrapper).
        phi_next = np.where(term, 0.0, phi_obs)
        if same_step:
            phi_next = np.where(trunc, phi_final, phi_next)
        shaping = self.beta * (self.gamma * phi_next - self._phi)
        # The true return (rows that only reset now start again at 0: EpisodeReturns).
        episode_return = self._returns.step(reward, done)
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            shaping = np.where(self._just_done, 0.0, shaping)  # this step only reset them
            self._just_done = done
        # phi(s) of the next step. For rows that just reset this is phi(reset obs);
        # for a NEXT_STEP terminal row it is unused (its next step is a reset).
        self._phi = phi_obs
        info["original_reward"] = np.asarray(reward).copy()
        info["shaping_reward"] = shaping
        # phi of the returned observation, as the single-env wrapper reports it (for
        # SAME_STEP rows that finished, that is the reset observation).
        info["potential"] = np.where(done, phi_obs, phi_next) if same_step else phi_next
        info["original_return"] = episode_return
        info["_original_reward"] = info["_shaping_reward"] = info["_potential"] = self._all
        info["_original_return"] = self._all
        return obs, reward + shaping, term, trunc, info

    def _checked(
        self,
        phi: np.ndarray,
        obs: np.ndarray,
        used: np.ndarray | None,
        rows: np.ndarray | None = None,
    ) -> np.ndarray:
        """``phi``, after checking it is finite where ``used``; ``rows`` maps back to sub-envs."""
        bad = ~np.isfinite(phi) if used is None else used & ~np.isfinite(phi)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            sub = int(rows[i]) if rows is not None else i
            raise non_finite_error(
                f"{self.env_id} (sub-env {sub})", int(self._t[sub]), obs[i], float(phi[i])
            )
        return phi
