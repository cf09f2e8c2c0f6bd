"""The CQL baseline potential: ``phi(s) = E_{x ~ pi(s)} min(Q1, Q2)(s, x)``.

SAC-style conservative Q-learning, CQL(H) (Kumar et al., 2020), as in the
common single-file implementations (CleanRL's SAC, CORL's ``cql.py``): twin Q
networks with Polyak targets, a tanh-Gaussian actor with (by default)
automatically tuned entropy weight, and the conservative penalty

    cql_alpha * ( T logsumexp_j [(Q(s, x_j) - log mu(x_j)) / T] - Q(s, x_data) )

per Q head, where the ``x_j`` are ``n_action_samples`` uniform actions on
``[-1, 1]^a`` (density ``mu = 2^-a``), as many policy actions at ``s`` and as
many at ``s'`` (densities from the actor), all evaluated at ``s``: the
importance-weighted estimate of ``log int exp Q(s, x) dx``. It pushes Q down on
actions the data does not support and up on the logged ones.

The potential the env applies is the actor's expected twin-min Q, estimated
with ``potential_samples`` fixed standard-normal draws stored in the
checkpoint (``action_noise``), so it is deterministic; see
``confounded_envs.potential.MLPPotential`` and :func:`expected_q`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import torch
from torch import nn

from potentials.hyperparams import check_config
from potentials.nets import LOG_STD_BOUNDS, HeadsMLP, TanhGaussian, export_sequential, polyak_update
from potentials.normalisation import OfflineArrays, RewardScale
from potentials.training import FitOutput, Phase, Trainer, minibatches

__all__ = ["CQLConfig", "fit_cql", "expected_q", "action_noise"]


@dataclass
class CQLConfig:
    """CQL hyperparameters; defaults follow CleanRL's SAC and the paper (batch 1028).

    The paper trains CQL with "the baseline implementation and training hyperparameters
    in CleanRL", which ships SAC (``sac_continuous_action.py``) and no CQL: its
    ``policy_lr`` 3e-4 and ``q_lr`` 1e-3 (its entropy weight's optimizer uses ``q_lr``
    too), tau 0.005 every step. The packaged CQL checkpoints were fitted with 3e-4 for the
    critics and the entropy weight (CORL's rate), before 2026-12-25; each checkpoint's
    ``hyperparameters`` record its own. The actor is updated every step, not CleanRL's
    two updates every second step (the same count)."""

    gamma: float = 0.99
    """discount of the Q-function, in [0, 1): at 1 the TD backup is no contraction and Q
    grows without bound on episodes that end by truncation (time limits)"""
    epochs: int = 350
    """passes over the data; 350 at batch 1028 is the paper's ~1M gradient steps on 3M
    transitions (on 300k transitions it is ~100k steps: raise it for the full budget)"""
    batch_size: int = 1028
    """minibatch size (the paper's)"""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor"""
    critic_lr: float = 1e-3
    """Adam learning rate of the twin Q networks (CleanRL SAC's q_lr)"""
    alpha_lr: float = 1e-3
    """Adam learning rate of the entropy temperature (with --autotune; CleanRL uses q_lr)"""
    hidden: int = 256
    """width of every hidden layer (actor and critics)"""
    layers: int = 2
    """hidden layers of the actor and of each Q network"""
    tau: float = 0.005
    """Polyak rate of the target Q networks (updated every step)"""
    autotune: bool = True
    """tune the SAC entropy weight towards target_entropy (CleanRL's default); else fixed alpha"""
    alpha: float = 0.2
    """the fixed SAC entropy weight when autotune is off"""
    target_entropy: float | None = None
    """entropy target of the autotuned weight; None: -action_dim"""
    cql_alpha: float = 5.0
    """weight of the conservative penalty"""
    cql_temperature: float = 1.0
    """temperature T of the penalty's logsumexp"""
    n_action_samples: int = 10
    """actions of each kind (uniform, policy at s, policy at s') in the penalty"""
    backup_entropy: bool = False
    """subtract alpha * log pi(x'|s') in the TD target (off as in CQL and CORL: Q stays a
    plain expected return, which is what the potential should be)"""
    potential_samples: int = 10
    """fixed noise samples exported to estimate E_x Q(s, x) in the potential"""
    seed: int = 0
    """seed of every random draw"""

    RANGES: ClassVar[dict[str, str]] = {
        "gamma": "fraction",  # < 1: the backup y + gamma Q' diverges on truncated episodes
        **dict.fromkeys(
            ["epochs", "batch_size", "hidden", "layers", "n_action_samples", "potential_samples"],
            "positive_int",
        ),
        **dict.fromkeys(["actor_lr", "critic_lr", "alpha_lr", "cql_temperature"], "positive"),
        "tau": "rate",
        "alpha": "nonnegative",
        "target_entropy": "finite",
        "cql_alpha": "nonnegative",
        "seed": "nonnegative_int",
    }
    """the range of each numeric field (:mod:`potentials.hyperparams`)"""

    def __post_init__(self) -> None:
        check_config(self)


class _Temperature(nn.Module):
    """``log alpha`` as a module, so the trainer snapshots it with the networks."""

    def __init__(self, alpha: float):
        super().__init__()
        self.log_alpha = nn.Parameter(torch.tensor(math.log(alpha)))

    def value(self) -> torch.Tensor:
        return self.log_alpha.exp()


def action_noise(cfg: CQLConfig, act_dim: int) -> torch.Tensor:
    """The fixed ``(potential_samples, act_dim)`` standard normals of the exported potential."""
    gen = torch.Generator().manual_seed(cfg.seed)
    return torch.randn((cfg.potential_samples, act_dim), generator=gen, device="cpu")


def expected_q(
    q: HeadsMLP, actor: TanhGaussian, s: torch.Tensor, noise: torch.Tensor
) -> torch.Tensor:
    """``(B,)`` the potential ``mean_k min_heads Q(s, tanh(mu + std * noise_k))`` in torch.

    The same formula ``MLPPotential`` evaluates from the checkpoint (tests compare them).
    """
    mu, log_std = actor.dist(s)  # (B, a)
    x = torch.tanh(mu + log_std.exp() * noise[:, None, :])  # (K, B, a)
    k, b, a = x.shape
    sx = torch.cat([s.expand(k, *s.shape), x], -1).reshape(k * b, -1)
    return q(sx).min(0).values.reshape(k, b).mean(0)


def _sa(s: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Q-network input ``[s, x]`` (the order ``MLPPotential`` feeds)."""
    return torch.cat([s, x], -1)


def _td_target(q_target, actor, temp, s2, y, done, cfg: CQLConfig, gen) -> torch.Tensor:
    with torch.no_grad():
        x2, lp2 = actor.sample(s2, generator=gen)
        q_next = q_target(_sa(s2, x2)).min(0).values
        if cfg.backup_entropy:
            q_next = q_next - temp * lp2
        return y + cfg.gamma * (1.0 - done) * q_next


def _penalty(q, actor, s, s2, x_dim: int, q_data, cfg: CQLConfig, gen):
    """``(2,)`` per head: T logsumexp_j [(Q(s, x_j) - log dens_j) / T] - Q(s, x_data), averaged."""
    n, b = cfg.n_action_samples, s.shape[0]
    with torch.no_grad():  # the sampled actions are constants of the critic loss
        x_rand = torch.rand((n, b, x_dim), generator=gen, device=gen.device).to(s) * 2 - 1
        x_pi, lp_pi = actor.sample(s, n, generator=gen)
        x_pi2, lp_pi2 = actor.sample(s2, n, generator=gen)
    acts = torch.cat([x_rand, x_pi, x_pi2])  # (3n, B, a), all scored at s
    log_dens = torch.cat([torch.full((n, b), -x_dim * math.log(2.0)).to(s), lp_pi, lp_pi2])
    q_ood = q(_sa(s.expand(3 * n, *s.shape), acts).reshape(3 * n * b, -1)).reshape(2, 3 * n, b)
    t = cfg.cql_temperature
    lse = t * torch.logsumexp((q_ood - log_dens) / t, dim=1)  # (2, B)
    return (lse - q_data).mean(1), q_ood.detach()


class _Learner:
    """The networks, optimisers and one gradient step of CQL."""

    def __init__(self, d: int, a: int, cfg: CQLConfig):
        torch.manual_seed(cfg.seed + 1)  # network init, as every method: seed + k
        self.q = HeadsMLP(d + a, 2, cfg.hidden, cfg.layers)
        self.q_target = HeadsMLP(d + a, 2, cfg.hidden, cfg.layers)
        self.q_target.load_state_dict(self.q.state_dict())
        self.q_target.requires_grad_(False)
        torch.manual_seed(cfg.seed + 2)
        self.actor = TanhGaussian(d, a, cfg.hidden, cfg.layers, squash=True)
        # Autotuned alpha starts at 1 (CleanRL's log_alpha = 0); a fixed one is cfg.alpha.
        self.temp = _Temperature(1.0 if cfg.autotune else cfg.alpha)
        self.temp.requires_grad_(cfg.autotune)
        self.opts: dict[str, torch.optim.Optimizer] = {
            "q": torch.optim.Adam(self.q.parameters(), lr=cfg.critic_lr),
            "actor": torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr),
        }
        if cfg.autotune:
            self.opts["alpha"] = torch.optim.Adam(self.temp.parameters(), lr=cfg.alpha_lr)
        self.a, self.cfg = a, cfg
        self.target_entropy = -float(a) if cfg.target_entropy is None else cfg.target_entropy

    def modules(self) -> dict[str, nn.Module]:
        return {"q": self.q, "q_target": self.q_target, "actor": self.actor, "temp": self.temp}

    def step(self, s, x, y, s2, done, gen: torch.Generator) -> dict[str, torch.Tensor]:
        cfg = self.cfg
        alpha = self.temp.value().detach()
        target = _td_target(self.q_target, self.actor, alpha, s2, y, done, cfg, gen)
        q_data = self.q(_sa(s, x))  # (2, B)
        td = (q_data - target).pow(2).mean(1).sum()
        penalty, q_ood = _penalty(self.q, self.actor, s, s2, self.a, q_data, cfg, gen)
        q_loss = td + cfg.cql_alpha * penalty.sum()
        self.opts["q"].zero_grad()
        q_loss.backward()
        self.opts["q"].step()
        actor_loss, lp = self._actor_step(s, alpha, gen)
        if cfg.autotune:
            alpha_loss = -(self.temp.value() * (lp + self.target_entropy)).mean()
            self.opts["alpha"].zero_grad()
            alpha_loss.backward()
            self.opts["alpha"].step()
        polyak_update(self.q_target, self.q, cfg.tau)
        n = cfg.n_action_samples
        # Tensors, not floats: one device sync per epoch instead of several per step.
        return {
            "td_loss": td.detach(),
            "cql_penalty": penalty.detach().sum(),
            "actor_loss": actor_loss,
            "alpha": alpha,
            "entropy": -lp.mean(),
            "q_data": q_data.detach().min(0).values.mean(),
            "q_random": q_ood[:, :n].min(0).values.mean(),
            "q_policy": q_ood[:, n : 2 * n].min(0).values.mean(),
        }

    def _actor_step(self, s, alpha, gen) -> tuple[torch.Tensor, torch.Tensor]:
        x_new, lp = self.actor.sample(s, generator=gen)
        self.q.requires_grad_(False)  # the actor's loss must not touch the critics' grads
        q_new = self.q(_sa(s, x_new)).min(0).values
        self.q.requires_grad_(True)
        loss = (alpha * lp - q_new).mean()
        self.opts["actor"].zero_grad()
        loss.backward()
        self.opts["actor"].step()
        return loss.detach(), lp.detach()


def _mean(xs: list[torch.Tensor]) -> float:
    """The mean of the 0-d tensors ``xs``, summed left to right from 0 as ``sum`` does
    (``sum``'s type is ``Tensor | Literal[0]``; this one's is a Tensor)."""
    total = 0 + xs[0]
    for x in xs[1:]:
        total = total + x
    return (total / len(xs)).item()


def fit_cql(
    arrays: OfflineArrays,
    cfg: CQLConfig,
    run_dir: str | Path,
    progress: bool = True,
    reward_scale: RewardScale | None = None,
) -> FitOutput:
    """CQL on normalised arrays; the potential is ``E_{x~pi(s)} min(Q1, Q2)(s, x)``.

    Bootstraps through truncated steps (only ``terminated`` ends the return).
    ``reward_scale`` is accepted as every fit's is (``potentials.fit`` passes it) and
    unused: CQL has no rule in reward units.
    """
    t = arrays.tensors()
    d, a = t["s"].shape[1], t["x"].shape[1]
    trainer = Trainer.for_fit(run_dir, cfg, arrays, progress, "epochs")
    learner = _Learner(d, a, cfg)
    done = t["terminated"].float()
    n = len(t["y"])

    def epoch(_: int) -> dict[str, float]:
        rows = []
        for idx in minibatches(n, cfg.batch_size, trainer.generator):
            rows.append(
                learner.step(
                    t["s"][idx],
                    t["x"][idx],
                    t["y"][idx],
                    t["s_next"][idx],
                    done[idx],
                    trainer.generator,
                )
            )
        return {k: _mean([r[k] for r in rows]) for k in rows[0]}

    phase = Phase("cql", cfg.epochs, learner.modules(), learner.opts, epoch)
    history = trainer.run(phase)
    noise = action_noise(cfg, a)
    tensors = {
        **learner.q.export(["q0", "q1"]),
        **export_sequential(learner.actor.net, "actor"),
        "action_noise": noise.numpy(),
    }
    network = {
        "heads": ["q0", "q1"],
        "reduce": "min",
        "actor": "actor",
        "action_noise": "action_noise",
        "log_std_bounds": list(LOG_STD_BOUNDS),
    }
    return FitOutput(
        tensors=tensors,
        network=network,
        history={"cql": history},
        extras={
            "q": learner.q,
            "q_target": learner.q_target,
            "actor": learner.actor,
            "noise": noise,
            "alpha": learner.temp.value().item(),
        },
    )
