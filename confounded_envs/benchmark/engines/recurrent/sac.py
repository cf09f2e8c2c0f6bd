"""Recurrent SAC for N seeds at once: the batched engine's SAC on segments of history.

Each seed's actor and critic read the history through their own GRU encoder
(``nets.py``). One :meth:`RecurrentSAC.update` is one gradient step of every seed on a
batch of segments ``(n, B, L)`` with a validity mask (``buffer.py``). From a segment's
transitions ``j = 0..L-1`` the encoder inputs are ``z_0 = (o_0, a_{-1}, r_{-1})`` and
``z_{j+1} = (o'_j, a_j, r_j)``, so the encoders' states ``h_0..h_L`` start from zero at
the segment's first step and ``h_{j+1}`` summarises the history up to ``o'_j``. Then,
with the batched engine's equations (``engines/batched/sac.py``) and every mean taken
over the valid transitions only:

1. critics: ``0.5 * sum_k mean_valid (Q_k(h^c_j, a_j) - y_j)^2`` with
   ``y_j = r_j + gamma (1 - terminated_j) (min_k Q'_k(h^t_{j+1}, a') - alpha log pi(a'))``,
   ``a' ~ pi(.|h^a_{j+1})`` (``h^a, h^c, h^t``: the actor's, critic's, target's states);
2. actor, every ``policy_frequency``-th update:
   ``mean_valid (alpha log pi(a|h^a_j) - min_k Q_k(h^c_j, a))`` through the Q heads
   just updated, on the critic encoder's states of this update (detached);
3. targets (encoder and heads): Polyak averaging with ``tau``.

The actor's, the critic's and the target's encoders each run once an update
(:meth:`RecurrentSAC.encode`); the actor's loss reuses its encoder's pass. Seeds'
losses are summed, which gives each seed exactly its own gradient (see the batched
engine's module doc).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import torch

from confounded_envs.benchmark.engines.batched.sac import (
    SACHyper,
    descend,
    frozen,
    polyak,
    seed_generator,
    seed_noise,
)
from confounded_envs.benchmark.engines.recurrent.nets import (
    RecurrentActor,
    RecurrentCritic,
    encode,
)

__all__ = ["RecurrentSAC", "encoder_inputs", "step_input"]


def step_input(
    obs: torch.Tensor, prev_action: torch.Tensor, prev_reward: torch.Tensor
) -> torch.Tensor:
    """One encoder input ``(o_i, a_{i-1}, r_{i-1})``: ``(..., obs), (..., act), (...)``."""
    return torch.cat([obs, prev_action, prev_reward.unsqueeze(-1)], dim=-1)


def encoder_inputs(batch: dict[str, torch.Tensor]) -> torch.Tensor:
    """The inputs ``z_0..z_L`` of segments ``(n, B, L, ...)``: ``(n, B, L + 1, d)``."""
    first = step_input(batch["obs"][:, :, :1], batch["prev_action"][:, :, :1],
                       batch["prev_reward"][:, :, :1])  # fmt: skip
    rest = step_input(batch["next_obs"], batch["action"], batch["reward"])
    return torch.cat([first, rest], dim=2)


class RecurrentSAC:
    """The recurrent learners of ``len(seeds)`` seeds, stacked.

    Args:
        obs_dim, act_dim: sizes of an observation and an action (the same for every seed).
        seeds: one torch stream per seed: the initial weights, then all policy noise.
        hyper: the update's hyperparameters (the batched engine's).
        device: where the nets live.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        seeds: Sequence[int],
        hyper: SACHyper,
        device: torch.device | str = "cpu",
    ):
        self.n, self.hyper, self.device = len(seeds), hyper, torch.device(device)
        self.act_dim = act_dim
        self.generators = [seed_generator(s) for s in seeds]
        arch, blocks = list(hyper.net_arch), hyper.residual_blocks
        self.actor = RecurrentActor(self.generators, obs_dim, act_dim, arch, blocks)
        self.critic = RecurrentCritic(self.generators, obs_dim, act_dim, arch, blocks)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        for net in (self.actor, self.critic, self.critic_target):
            net.to(self.device)
        self.actor_opt = torch.optim.Adam(
            self.actor.parameters(), lr=hyper.policy_lr, foreach=False
        )
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=hyper.q_lr, foreach=False)
        self.updates = 0

    @property
    def hidden(self) -> int:
        return self.actor.encoder.hidden

    def noise(self, batch: int) -> torch.Tensor:
        """Standard normal noise ``(n, batch, act_dim)``, each seed from its own stream."""
        return seed_noise(self.generators, batch, self.act_dim, self.device)

    # -- acting ----------------------------------------------------------------------
    def initial_state(self) -> torch.Tensor:
        """The actor encoder's state before an episode's first step: ``(n, 1, H)``."""
        return self.actor.encoder.zeros(1, self.device)

    @torch.no_grad()
    def observe(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """The actor encoder's next state from input ``x`` ``(n, 1, d)`` and state ``h``."""
        return self.actor.encoder.step(x, h)

    @torch.no_grad()
    def act(self, h: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        """Actions in ``[-1, 1]`` ``(n, 1, act_dim)`` from the actor encoder's states."""
        if deterministic:
            return self.actor.head.deterministic(h)
        return self.actor.head.sample(h, self.noise(h.shape[1]))[0]

    # -- learning --------------------------------------------------------------------
    def update(self, batch: dict[str, torch.Tensor], mask: torch.Tensor) -> dict[str, torch.Tensor]:
        """One gradient step of every seed on segments ``(n, B, L, ...)``, ``mask`` ``(n, B, L)``.

        Returns:
            each seed's critic loss and (when the actor was updated) actor loss, ``(n,)``.
        """
        h = self.hyper
        n, b, length = mask.shape
        flat = b * length
        m = mask.reshape(n, flat).float()
        count = m.sum(-1).clamp(min=1.0)
        ha, hc, ht = self.encode(encoder_inputs(batch))
        action = batch["action"].reshape(n, flat, -1)
        with torch.no_grad():
            next_a, next_logp = self.actor.head.sample(ha[:, :, 1:].reshape(n, flat, -1),
                                                       self.noise(flat))  # fmt: skip
            q_next = self.critic_target.heads(ht[:, :, 1:].reshape(n, flat, -1), next_a)
            done = batch["terminated"].reshape(n, flat)
            y = batch["reward"].reshape(n, flat) + h.gamma * (1 - done) * (
                q_next.min(dim=1).values - h.alpha * next_logp
            )
        states = hc[:, :, :-1].reshape(n, flat, -1)
        q = self.critic.heads(states, action)  # (n, 2, B L)
        critic_loss = 0.5 * ((q - y.unsqueeze(1)).pow(2) * m.unsqueeze(1)).sum(-1).div(
            count.unsqueeze(1)
        ).sum(1)
        actor_now = self.updates % h.policy_frequency == 0
        descend(self.critic_opt, critic_loss)
        losses = {"critic_loss": critic_loss.detach()}
        if actor_now:
            obs_states = ha[:, :, :-1].reshape(n, flat, -1)
            losses["actor_loss"] = self._update_actor(obs_states, states.detach(), m, count)
        self._polyak()
        self.updates += 1
        return losses

    def _update_actor(
        self, ha: torch.Tensor, hc: torch.Tensor, m: torch.Tensor, count: torch.Tensor
    ) -> torch.Tensor:
        with frozen(self.critic):  # only the actor's gradient is needed
            a, logp = self.actor.head.sample(ha, self.noise(ha.shape[1]))
            q_pi = self.critic.heads(hc, a).min(dim=1).values
            actor_loss = ((self.hyper.alpha * logp - q_pi) * m).sum(-1) / count
            descend(self.actor_opt, actor_loss)
        return actor_loss.detach()

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The actor's, the critic's and the target's encoder states over ``x``.

        Three passes, not one stack of the three: each loss's backward then runs
        through its own encoder only (a stack's backward runs through all three, twice),
        and the target's pass records no graph. About 25% less time an update.
        """
        (ha,) = encode([self.actor.encoder], x)
        (hc,) = encode([self.critic.encoder], x)
        with torch.no_grad():
            (ht,) = encode([self.critic_target.encoder], x)
        return ha, hc, ht

    def _polyak(self) -> None:
        polyak(self.critic, self.critic_target, self.hyper.tau)
