"""One seed's recurrent policy, loaded from its run folder (nothing unpickled).

A recurrent policy remembers: it is reset at every episode start and told the reward of
each step, as the engine's evaluation does::

    from confounded_envs.benchmark.engines.recurrent.policy import load_recurrent_policy

    policy = load_recurrent_policy("runs/bench/ConfoundedHopper-v5-mask2/recurrent/seed0")
    obs, _ = env.reset(seed=0)
    policy.reset()
    while True:
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        policy.reward(reward)
        if terminated or truncated:
            break
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from confounded_envs.benchmark.config import RunConfig
from confounded_envs.benchmark.engines.batched.policy import (
    checked_action_space,
    read_snapshot,
    to_env,
)
from confounded_envs.benchmark.engines.batched.sac import SACHyper
from confounded_envs.benchmark.engines.batched.snapshot import LEARNER_FILE, load_seed_tensors
from confounded_envs.benchmark.engines.recurrent.sac import RecurrentSAC, step_input
from confounded_envs.errors import UserError

__all__ = ["RecurrentPolicy", "load_recurrent_policy"]


class RecurrentPolicy:
    """``obs -> action`` of one seed of a recurrent run, with its memory of the episode.

    Call :meth:`reset` at every episode start and :meth:`reward` after every step.

    Attributes:
        config: the run's settings.
        timesteps: the step the snapshot was taken at.
        obs_dim, act_dim: the sizes the nets take and give.
    """

    def __init__(self, sac: RecurrentSAC, obs_dim: int, action_space: Any, config: RunConfig,
                 timesteps: int):  # fmt: skip
        self.sac, self.action_space = sac, action_space
        self.config, self.timesteps = config, timesteps
        self.obs_dim, self.act_dim = obs_dim, sac.act_dim
        self.reset()

    def reset(self) -> None:
        """Forget the episode: a zero state, previous action and reward."""
        self._state = self.sac.initial_state()
        self._prev_action = torch.zeros(1, 1, self.act_dim, device=self.sac.device)
        self._prev_reward = torch.zeros(1, 1, device=self.sac.device)

    def reward(self, reward: float) -> None:
        """The reward of the step just taken (the next step's input)."""
        self._prev_reward = torch.full((1, 1), float(reward), device=self.sac.device)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        o = torch.as_tensor(np.asarray(obs, dtype=np.float32)[None, None], device=self.sac.device)
        self._state = self.sac.observe(step_input(o, self._prev_action, self._prev_reward),
                                       self._state)  # fmt: skip
        a = self.sac.act(self._state, deterministic=True)
        self._prev_action = a
        return to_env(a[0, 0].cpu().numpy(), self.action_space)


def load_recurrent_policy(
    run: str | Path, action_space: Any = None, device: str | torch.device = "cpu"
) -> RecurrentPolicy:
    """The deterministic policy of the recurrent run folder ``run``
    (``OUT/<env>/recurrent/seed<k>``), from its newest complete snapshot.

    Raises:
        UserError: no ``config.json``, not a recurrent run, no snapshot, or an action
            space of another size than the nets'.
    """
    run = Path(run)
    cfg, _, state, tensors = read_snapshot(run, "recurrent")
    if "actor.encoder.embed.weight" not in tensors:
        raise UserError(f"{run}: {LEARNER_FILE} has no recurrent actor (not this engine's)")
    act_dim = int(tensors["actor.head.net.output.weight"].shape[-1]) // 2
    obs_dim = int(tensors["actor.encoder.embed.weight"].shape[0]) - act_dim - 1
    space = checked_action_space(run, cfg, action_space, act_dim)
    sac = RecurrentSAC(obs_dim, act_dim, [cfg.seed], SACHyper.from_config(cfg.sac), device)
    load_seed_tensors(sac, 0, tensors, state)
    return RecurrentPolicy(sac, obs_dim, space, cfg, int(state["timesteps"]))
