"""SAC for N seeds at once: SB3's equations with a fixed alpha, the seeds' losses summed.

Summing the seeds' losses gives each seed's parameters exactly the gradient of its own
loss (the other terms do not depend on them), and Adam works element by element, so a
seed learns as it would alone. Each seed draws its policy noise from its own
``torch.Generator``. One :meth:`BatchedSAC.update` is one gradient step of every seed:

1. critics: ``0.5 * sum_j mean (Q_j(s, a) - y)^2`` with
   ``y = r + gamma (1 - terminated) (min_j Q'_j(s', a') - alpha log pi(a'|s'))``,
   ``a' ~ pi(.|s')``;
2. actor, every ``policy_frequency``-th update (TD3's delay; the first update included):
   ``mean (alpha log pi(a|s) - min_j Q_j(s, a))``, ``a ~ pi(.|s)``, through the critics
   just updated (as SB3), whose own gradients are not computed;
3. targets: Polyak averaging with ``tau`` after every update.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch

from confounded_envs.benchmark.engines.batched.nets import Actor, TwinCritic
from confounded_envs.benchmark.engines.batched.precision import autocast

if TYPE_CHECKING:
    from confounded_envs.benchmark.config import SACConfig

__all__ = ["SACHyper", "BatchedSAC", "seed_generator", "polyak", "frozen", "descend", "seed_noise"]


@dataclass(frozen=True)
class SACHyper:
    """The update's hyperparameters (the benchmark's SACConfig, resolved)."""

    policy_lr: float = 3e-4
    q_lr: float = 1e-3
    alpha: float = 0.2
    gamma: float = 0.99
    tau: float = 0.005
    policy_frequency: int = 2
    net_arch: tuple[int, ...] = (256, 256)
    residual_blocks: int = 0

    @classmethod
    def from_config(cls, s: SACConfig) -> SACHyper:
        """The update's settings of a run's ``SACConfig`` (the runner's and the loader's)."""
        return cls(
            policy_lr=s.policy_lr, q_lr=s.q_lr, alpha=float(s.ent_coef), gamma=s.gamma,
            tau=s.tau, policy_frequency=int(s.policy_frequency or 2),
            net_arch=tuple(s.net_arch), residual_blocks=s.residual_blocks,
        )  # fmt: skip


def seed_generator(seed: int, device: torch.device | str = "cpu") -> torch.Generator:
    """The torch stream of one seed (init, then policy noise)."""
    g = torch.Generator(device=device)
    g.manual_seed(seed)
    return g


class BatchedSAC:
    """The learners of ``len(seeds)`` seeds, stacked.

    Args:
        obs_dim, act_dim: sizes of an observation and an action (the same for every seed).
        seeds: one torch stream per seed: the initial weights, then all policy noise.
        hyper: the update's hyperparameters.
        device: where the nets live.
        precision: ``"fp32"`` or ``"bf16"`` (matmuls only; see ``precision``).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        seeds: Sequence[int],
        hyper: SACHyper,
        device: torch.device | str = "cpu",
        precision: str = "fp32",
    ):
        self.n, self.hyper = len(seeds), hyper
        self.device, self.precision = torch.device(device), precision
        self.act_dim = act_dim
        # Init on the CPU from the CPU streams, so CPU and CUDA runs start alike.
        self.generators = [seed_generator(s) for s in seeds]
        arch, blocks = list(hyper.net_arch), hyper.residual_blocks
        self.actor = Actor(self.generators, obs_dim, act_dim, arch, blocks).to(self.device)
        self.critic = TwinCritic(self.generators, obs_dim, act_dim, arch, blocks).to(self.device)
        self.critic_target = TwinCritic(self.generators, obs_dim, act_dim, arch, blocks)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.to(self.device).requires_grad_(False)
        # foreach=False: the per-tensor loop is elementwise the same for any number of seeds.
        self.actor_opt = torch.optim.Adam(
            self.actor.parameters(), lr=hyper.policy_lr, foreach=False
        )
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=hyper.q_lr, foreach=False)
        self.updates = 0

    # -- acting ----------------------------------------------------------------------
    def noise(self, batch: int) -> torch.Tensor:
        """Standard normal noise ``(n, batch, act_dim)``, each seed from its own stream."""
        return seed_noise(self.generators, batch, self.act_dim, self.device)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        """Actions in ``[-1, 1]`` for observations ``(n, B, obs_dim)``."""
        with autocast(self.precision, self.device):
            if deterministic:
                return self.actor.deterministic(obs)
            return self.actor.sample(obs, self.noise(obs.shape[1]))[0]

    # -- learning --------------------------------------------------------------------
    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """One gradient step of every seed; ``batch`` fields are ``(n, B, ...)``.

        Returns:
            each seed's critic loss and (when the actor was updated) actor loss, ``(n,)``.
        """
        h = self.hyper
        obs, next_obs = batch["obs"], batch["next_obs"]
        b = obs.shape[1]
        with autocast(self.precision, self.device):
            with torch.no_grad():
                next_a, next_logp = self.actor.sample(next_obs, self.noise(b))
                q_next = self.critic_target(next_obs, next_a).min(dim=1).values
                y = batch["reward"] + h.gamma * (1 - batch["terminated"]) * (
                    q_next - h.alpha * next_logp
                )
            q = self.critic(obs, batch["action"])
            critic_loss = 0.5 * (q - y.unsqueeze(1)).pow(2).mean(-1).sum(1)
        descend(self.critic_opt, critic_loss)
        losses = {"critic_loss": critic_loss.detach()}
        if self.updates % h.policy_frequency == 0:
            losses["actor_loss"] = self._update_actor(obs, b)
        self._polyak()
        self.updates += 1
        return losses

    def _update_actor(self, obs: torch.Tensor, b: int) -> torch.Tensor:
        h = self.hyper
        with frozen(self.critic):  # only the actor's gradient is needed
            with autocast(self.precision, self.device):
                a, logp = self.actor.sample(obs, self.noise(b))
                q_pi = self.critic(obs, a).min(dim=1).values
                actor_loss = (h.alpha * logp - q_pi).mean(-1)
            descend(self.actor_opt, actor_loss)
        return actor_loss.detach()

    def _polyak(self) -> None:
        polyak(self.critic, self.critic_target, self.hyper.tau)


def seed_noise(
    generators: Sequence[torch.Generator], batch: int, act_dim: int, device: torch.device
) -> torch.Tensor:
    """Standard normal noise ``(n, batch, act_dim)``, seed ``i``'s from ``generators[i]``
    (drawn on the CPU, so CPU and CUDA runs draw alike)."""
    z = [torch.randn(batch, act_dim, generator=g) for g in generators]
    return torch.stack(z).to(device)


@contextmanager
def frozen(net: torch.nn.Module) -> Iterator[None]:
    """``net``'s parameters need no gradient inside (the critic in the actor's step)."""
    net.requires_grad_(False)
    try:
        yield
    finally:
        net.requires_grad_(True)


def descend(opt: torch.optim.Optimizer, loss: torch.Tensor) -> None:
    """One optimizer step on the seeds' summed loss (each seed gets its own gradient)."""
    opt.zero_grad(set_to_none=True)
    loss.sum().backward()
    opt.step()


@torch.no_grad()
def polyak(net: torch.nn.Module, target: torch.nn.Module, tau: float) -> None:
    """``target <- (1 - tau) target + tau net``, parameter by parameter."""
    for p, t in zip(net.parameters(), target.parameters(), strict=True):
        t.mul_(1 - tau).add_(p, alpha=tau)
