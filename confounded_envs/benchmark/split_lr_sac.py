"""SB3 SAC with the paper's separate actor and critic learning rates.

SB3 has one ``learning_rate``, and ``SAC.train`` resets *every* optimizer to it
at each call, so setting the critic optimizer's lr once after construction does
not stick. :class:`SplitLRSAC` keeps a second schedule for the critic and
overrides ``_update_learning_rate`` to apply each schedule to its optimizer.
"""

from __future__ import annotations

import gymnasium as gym
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.common.utils import update_learning_rate

try:  # SB3 >= 2.6; get_schedule_fn is deprecated there
    from stable_baselines3.common.utils import FloatSchedule as _schedule
except ImportError:  # pragma: no cover - older SB3
    from stable_baselines3.common.utils import (  # type: ignore[assignment]
        get_schedule_fn as _schedule,
    )

from confounded_envs.benchmark.config import SACConfig

__all__ = ["SplitLRSAC", "make_sac", "without_log_folder"]


def without_log_folder(model: BaseAlgorithm) -> BaseAlgorithm:
    """Give an SB3 model a logger that writes nothing, and return the model.

    Why: SB3's default logger makes a folder ``/tmp/SB3-<time>`` at every ``learn`` of a
    model without one (even with ``verbose=0``), one per job and resume, never removed.
    Our runs log through their own CSVs, so SB3's logger has nothing to keep.
    """
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


class SplitLRSAC(SAC):
    """SAC whose critic optimizer follows ``critic_learning_rate``.

    ``learning_rate`` drives the actor (and the entropy optimizer, when alpha is
    tuned). Saved and loaded like any SB3 model: the critic schedule is part of
    the pickled attributes.
    """

    def __init__(self, *args, critic_learning_rate: float | Schedule | None = None, **kwargs):
        self.critic_learning_rate = critic_learning_rate
        super().__init__(*args, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        lr = (
            self.critic_learning_rate
            if self.critic_learning_rate is not None
            else self.learning_rate
        )
        self.critic_lr_schedule = _schedule(lr)
        update_learning_rate(self.critic.optimizer, self.critic_lr_schedule(1.0))

    def _update_learning_rate(
        self, optimizers: list[th.optim.Optimizer] | th.optim.Optimizer
    ) -> None:
        optimizers = optimizers if isinstance(optimizers, list) else [optimizers]
        progress = self._current_progress_remaining
        self.logger.record("train/learning_rate", self.lr_schedule(progress))
        self.logger.record("train/critic_learning_rate", self.critic_lr_schedule(progress))
        for opt in optimizers:
            schedule = self.critic_lr_schedule if opt is self.critic.optimizer else self.lr_schedule
            update_learning_rate(opt, schedule(progress))


def make_sac(cfg: SACConfig, env: gym.Env, seed: int) -> SplitLRSAC:
    """A fresh SAC learner with ``cfg``'s hyperparameters."""
    return SplitLRSAC(
        "MlpPolicy",
        env,
        learning_rate=cfg.policy_lr,
        critic_learning_rate=cfg.q_lr,
        buffer_size=cfg.buffer_size,
        learning_starts=cfg.learning_starts,
        batch_size=cfg.batch_size,
        tau=cfg.tau,
        gamma=cfg.gamma,
        train_freq=cfg.train_freq,
        gradient_steps=cfg.gradient_steps,
        ent_coef=cfg.ent_coef,
        target_update_interval=cfg.target_update_interval,
        policy_kwargs={"net_arch": list(cfg.net_arch)},
        seed=seed,
        device=cfg.device,
        verbose=0,
    )
