"""The envs of the protocol: what each method trains on, and what it is evaluated on.

Every method is evaluated on the *unshaped* reward: the eval env of a shaped
method is the same confounded ID with ``shaping=None``. ``constant`` trains with
``shaping="constant"``, ``causal-invariant`` with the causal potential at
``gamma_pbrs`` = SAC's gamma (see :func:`~confounded_envs.benchmark.config.shaping_of`).
``full`` trains and
evaluates on the unmasked base task; ``framestack`` on the masked env with the
last ``k`` observations stacked and flattened (a memory baseline standing in
for the paper's Recurrent SAC, which SB3 does not have).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import FlattenObservation, FrameStackObservation

import confounded_envs  # noqa: F401  (registers the confounded IDs, also in worker processes)
from confounded_envs.benchmark.config import (
    INVARIANT_ARMS,
    RunConfig,
    SACConfig,
    check_arm,
    shaping_of,
)
from confounded_envs.errors import UserError
from confounded_envs.ids import parse_confounded_id
from confounded_envs.registration import make_base
from confounded_envs.wrappers import PotentialShapedReward
from confounded_envs.wrappers.mask_observation import env_name

__all__ = [
    "Float32Observation",
    "base_id_of",
    "env_key",
    "make_env",
    "make_train_env",
    "make_eval_env",
    "shaping_info",
]


def base_id_of(env_id: str) -> str:
    """``"ConfoundedHopper-v5-mask2"`` -> ``"Hopper-v5"``; other IDs are returned as they are."""
    parsed = parse_confounded_id(env_id)
    return parsed[0] if parsed else env_id


def env_key(env_id: str, method: str) -> str:
    """The results-tree folder of (env, method): ``full`` runs live under the base task,
    so one full-state run serves every mask of that task."""
    return base_id_of(env_id) if method == "full" else env_id


class Float32Observation(gym.ObservationWrapper):
    """Cast observations to float32.

    Why: SB3's replay buffer stores observations in the space's dtype (float64 for
    MuJoCo), and its networks compute in float32 anyway; float32 halves the buffer's
    memory and every snapshot's size. Shaping happens inside, on the original values.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, gym.spaces.Box):
            raise UserError(
                f"{env_name(env)} has observation space {space}, but the benchmark's SAC needs "
                "a Box (vector) observation; pick a task with one."
            )
        self.observation_space = gym.spaces.Box(
            space.low.astype(np.float32), space.high.astype(np.float32), dtype=np.float32
        )

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return np.asarray(observation, dtype=np.float32)


def _make_base(base_id: str, **kwargs: Any) -> gym.Env:
    return make_base(base_id, **kwargs)


def make_env(
    env_id: str,
    method: str = "none",
    *,
    shaped: bool = True,
    frame_stack: int = 4,
    max_episode_steps: int | None = None,
    beta: float | None = None,
    gamma_pbrs: float | None = None,
    checkpoint_dir: str | None = None,
    registry: str | None = None,
) -> gym.Env:
    """The env ``method`` sees on ``env_id``; ``shaped=False`` drops the PBRS term.

    ``gamma_pbrs`` None is the arm's own: SAC's default gamma for an invariant arm,
    else 1.0 (the paper's).
    """
    check_arm(method)
    kwargs: dict[str, Any] = {}
    if max_episode_steps is not None:
        kwargs["max_episode_steps"] = max_episode_steps
    if method == "full":
        return Float32Observation(_make_base(base_id_of(env_id), **kwargs))
    shaping = shaping_of(method)
    if shaped and shaping is not None:
        if gamma_pbrs is None:
            gamma_pbrs = SACConfig().gamma if method in INVARIANT_ARMS else 1.0
        kwargs.update(
            shaping=shaping,
            beta=beta,
            gamma_pbrs=gamma_pbrs,
            checkpoint_dir=checkpoint_dir,
            registry=registry,
        )
    env = gym.make(env_id, **kwargs)
    if method == "framestack":
        env = FlattenObservation(FrameStackObservation(env, stack_size=frame_stack))
    return Float32Observation(env)


def make_train_env(cfg: RunConfig) -> gym.Env:
    """The training env of a run (shaped for the PBRS methods).

    Raises:
        UserError: the task's actions are not continuous (a Box): SAC cannot train it.
    """
    env = make_env(
        cfg.env_id,
        cfg.method,
        shaped=True,
        frame_stack=cfg.frame_stack,
        max_episode_steps=cfg.max_episode_steps,
        beta=cfg.beta,
        gamma_pbrs=cfg.gamma_pbrs,
        checkpoint_dir=cfg.checkpoint_dir,
        registry=cfg.registry,
    )
    if not isinstance(env.action_space, gym.spaces.Box):
        space = env.action_space
        env.close()
        raise UserError(
            f"{cfg.env_id} has action space {space}, but the benchmark trains SAC, which "
            "needs a continuous (Box) action space; pick a task with one."
        )
    return env


def make_eval_env(
    env_id: str,
    method: str = "none",
    *,
    frame_stack: int = 4,
    max_episode_steps: int | None = None,
) -> gym.Env:
    """The protocol's evaluation env: never shaped, same observations as training.

    For your own algorithm on a confounded ID, ``make_eval_env(env_id)`` is all you
    need; ``method="full"`` gives the unmasked base task and ``"framestack"`` the
    stacked observations of that baseline.
    """
    return make_env(
        env_id, method, shaped=False, frame_stack=frame_stack, max_episode_steps=max_episode_steps
    )


def _find_shaper(env: gym.Env) -> PotentialShapedReward | None:
    while isinstance(env, gym.Wrapper):
        if isinstance(env, PotentialShapedReward):
            return env
        env = env.env
    return None


def shaping_info(env: gym.Env) -> dict[str, Any]:
    """What was actually applied (resolved beta, potential file and hash), for config.json.

    Read from the env's own potential (the file ``gym.make`` loaded and the sha256 it was
    verified against), never looked up again: a second lookup could find another file.
    """
    from confounded_envs.potential import ConstantPotential, MLPPotential

    shaper = _find_shaper(env)
    if shaper is None:
        return {"shaped": False}
    info: dict[str, Any] = {"shaped": True, "beta": shaper.beta, "gamma_pbrs": shaper.gamma}
    potential = shaper.potential
    if isinstance(potential, ConstantPotential):
        # c, and the causal checkpoint whose phi_mean it is (None when c was given).
        info["constant"] = potential.value
    if isinstance(potential, (MLPPotential, ConstantPotential)) and potential.source:
        info.update(potential_path=str(potential.source), potential_sha256=potential.sha256)
    return info
