"""The causal upper-bound potential: the paper's Algorithm 1.

Phase 1 fits the environment models on the masked data: a tanh-Gaussian
behaviour policy ``P(x|s)`` and a Gaussian model of ``s' - s`` given
``(s, x)``, by maximum likelihood, keeping the states with the best held-out
loss. Phase 2 regresses twin value networks onto the causal Bellman target

    p * (y + gamma (1 - d) V'(s')) + (1 - p) * (b + gamma (1 - d) V_not)

where ``V'`` is the min of the twin Polyak targets, ``b`` the largest
normalised reward, ``V_not`` the best value of "the road not taken" (K
alternative actions from the policy, pushed away from the taken one, their
next states predicted by the model; never below ``V'(s')``), and ``p`` the
taken action's density relative to the alternatives' (the paper's rule; or, with
``propensity="box"``, the behaviour policy's mass in the box around the taken action).

Speed: the phase-1 models are frozen in phase 2, so everything they produce
(``p``, the K predicted next states, the predicted next state of truncated
steps) is computed once for the whole dataset (:func:`prepare_targets`) and
phase 2 only runs the value networks: the ``(1 + K) * B`` target rows in one
fused twin-network call per step. ``fresh_alternatives=True`` redraws the
alternatives every step instead (the slow reference; same target formula).

The fit records ``p``'s quantiles and the share of log densities at each clamp in its
checkpoint's ``metrics["propensity"]`` (:func:`propensity`; checkpoints made before
have none, and ``python -m potentials.checkpoint_report`` says "not recorded").
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Literal

import torch

from confounded_envs.errors import UserError
from potentials.hyperparams import check_config
from potentials.nets import HeadsMLP, TanhGaussian, polyak_update
from potentials.normalisation import OfflineArrays, RewardScale
from potentials.training import FitOutput, Phase, Trainer, minibatches

__all__ = [
    "CausalConfig",
    "Prepared",
    "fit_causal",
    "prepare_targets",
    "alternatives",
    "relative_density",
    "data_weight",
    "propensity",
    "plateaued",
    "bound_in_reward_units",
    "phase1_losses",
    "phase1_step",
]


Propensity = Literal["paper", "box"]
"""the rules for the data branch's weight p (:attr:`CausalConfig.propensity`)"""
AlternativesClamp = Literal["mean", "each"]
"""where the paper rule clamps the alternatives' log densities
(:attr:`CausalConfig.alternatives_clamp`)"""


@dataclass
class CausalConfig:
    """Offline hyperparameters; defaults are the paper's (Table "Offline Hyper Parameters").

    Where the paper is silent or ambiguous the defaults follow the authors' public
    implementation as the project's issue reports it: targets updated every 3 steps
    (the table's "Policy Training Frequency 3"; its "Target Update Interval" is 1),
    plain ReLU MLPs (the table lists "3 residual blocks"), rewards standardised
    ``(y - mean) / std`` for the paper's "mean-normalised" (stored in the checkpoint),
    the alternatives' mean log density clamped (:attr:`alternatives_clamp`).

    Known differences from the authors' code where the paper is silent (kept: none is a
    hyperparameter the paper gives, and each would change every fit): no weight decay on
    the phase-1 nets (theirs 1e-5 on every net; here the value nets only); PyTorch's
    default initialisation (theirs uniform in [-0.01, 0.01], zero biases); an alternative
    inside the gap is pushed away from the taken action on the side it was drawn (theirs
    +0.1, or -0.1 near the upper bound); phase 1 keeps the truncated steps (theirs drops
    them: a truncation's logged next state is a true one in Gymnasium's API).
    """

    gamma: float = 0.99
    """discount of the value bound, in [0, 1) (the value clip divides by 1 - gamma)"""
    model_epochs: int = 50
    """phase 1: epochs of the behaviour policy and state-difference model"""
    value_epochs: int = 200
    """phase 2: epochs of the value bound"""
    batch_size: int = 1028
    """minibatch size (both phases)"""
    policy_lr: float = 1e-4
    """Adam learning rate of the behaviour policy P(x|s)"""
    model_lr: float = 1e-5
    """Adam learning rate of the state-difference model"""
    value_lr: float = 1e-4
    """Adam learning rate of the twin value networks"""
    weight_decay: float = 1e-5
    """Adam weight decay of the value networks"""
    tau: float = 0.005
    """Polyak rate of the target value networks"""
    target_update_every: int = 3
    """steps between Polyak updates of the targets"""
    hidden: int = 128
    """width of every hidden layer"""
    value_layers: int = 4
    """hidden layers of each value network"""
    model_layers: int = 3
    """hidden layers of the policy and the state-difference model"""
    n_alternatives: int = 25
    """K: alternative actions drawn for the road not taken"""
    min_action_gap: float = 0.1
    """alternatives are pushed at least this far from the taken action in every dim (with
    ``propensity="box"``, also the half-width of the box whose mass is p)"""
    propensity: Propensity = "paper"
    """the weight p of the data's branch: ``paper``, the paper's rule (the taken action's
    log density against the alternatives' mean, through a sigmoid); ``box``, Theorem 1's
    propensity P(x|s) read as the behaviour policy's mass in the box of half-width
    ``min_action_gap`` around the taken action, the box the alternatives are pushed out
    of (docs/informativeness.md compares the two)"""
    log_density_min: float = -50.0
    """clamp of the log densities in p (lower)"""
    log_density_max: float = -0.01
    """clamp of the log densities in p (upper)"""
    alternatives_clamp: AlternativesClamp = "mean"
    """with ``propensity="paper"``, what of the alternatives is clamped: ``mean``, their
    mean log density (the authors' code: ``clamp(mean_k log P(x_k|s))``); ``each``, every
    alternative's log density before the mean (the packaged checkpoints' fits, made before
    this option; a record without the key was made so). ``each`` lowers the mean where
    alternatives sit above the upper clamp, so its p is the higher one unless some sit
    below the lower clamp"""
    val_fraction: float = 0.05
    """share of transitions held out to select the phase-1 models"""
    fresh_alternatives: bool = False
    """redraw the alternatives every step (slow reference) instead of once"""
    stop_tolerance: float = 0.0
    """phase 2 ends before ``value_epochs`` once the mean bound (the epoch's mean of the
    value over its minibatches, in the data's reward units) moved by less than this
    fraction of itself over the last ``stop_window`` epochs; 0: never (the paper's fixed
    count). Issue 21's refits use 0.005 with up to 200 epochs"""
    stop_window: int = 10
    """epochs over which ``stop_tolerance`` measures the move"""
    bf16_targets: bool = False
    """evaluate the target networks' matmuls in bfloat16 (fast on CPUs with AMX); accuracy
    and speed in docs/performance.md"""
    seed: int = 0
    """seed of every random draw"""

    BEFORE: ClassVar[dict[str, Any]] = {"alternatives_clamp": "each"}
    """the value a setting had before it became an option: a saved fit (or checkpoint
    record) without the key was made with it, not with today's default"""

    RANGES: ClassVar[dict[str, str]] = {
        "gamma": "fraction",  # < 1: the value clip is [min, max] reward / (1 - gamma)
        **dict.fromkeys(
            ["model_epochs", "value_epochs", "batch_size", "target_update_every", "hidden"],
            "positive_int",
        ),
        **dict.fromkeys(["value_layers", "model_layers", "n_alternatives"], "positive_int"),
        **dict.fromkeys(["policy_lr", "model_lr", "value_lr"], "positive"),
        "weight_decay": "nonnegative",
        "tau": "rate",
        "min_action_gap": "nonnegative",
        "log_density_min": "finite",
        "log_density_max": "finite",
        "val_fraction": "fraction",
        "stop_tolerance": "nonnegative",
        "stop_window": "positive_int",
        "seed": "nonnegative_int",
    }
    """the range of each numeric field (:mod:`potentials.hyperparams`)"""

    def __post_init__(self) -> None:
        check_config(self)
        if self.propensity == "box" and self.min_action_gap <= 0:
            raise UserError(
                "bad CausalConfig: propensity='box' needs min_action_gap > 0 (the box's "
                "half-width): at 0 every p is 0 and the bound is its ceiling; give e.g. 0.1"
            )
        if not self.log_density_min < self.log_density_max:
            raise UserError(
                f"bad CausalConfig: log_density_min ({self.log_density_min}) must be below "
                f"log_density_max ({self.log_density_max})"
            )


@dataclass
class Prepared:
    """Phase-2 inputs made once from the frozen phase-1 models.

    ``p`` (N,) the data branch's weight (:func:`data_weight`), ``s_alt`` (N, K, d) the
    predicted next states of the alternatives, ``s_next`` (N, d) the next state
    used for bootstrapping (the model's prediction on truncated steps); ``clamp_hits``
    how many log densities of ``p`` sat at each clamp (:data:`CLAMPS`).
    """

    p: torch.Tensor
    s_alt: torch.Tensor
    s_next: torch.Tensor
    clamp_hits: dict[str, int] | None = None


def _models(d: int, a: int, cfg: CausalConfig) -> tuple[TanhGaussian, TanhGaussian]:
    policy = TanhGaussian(d, a, cfg.hidden, cfg.model_layers, squash=True)
    model = TanhGaussian(d + a, d, cfg.hidden, cfg.model_layers, squash=False)
    return policy, model


def phase1_losses(policy, model, s, x, delta) -> tuple[torch.Tensor, torch.Tensor]:
    """Phase 1's two negative log-likelihoods on a minibatch: the behaviour policy's
    ``P(x|s)`` and the state-difference model's ``P(s' - s | s, x)``."""
    return -policy.log_prob(s, x).mean(), -model.log_prob(torch.cat([s, x], -1), delta).mean()


def phase1_step(opt_p, opt_m, lp: torch.Tensor, lm: torch.Tensor) -> None:
    """One gradient step of each phase 1 net on its own loss (the nets share nothing)."""
    opt_p.zero_grad()
    lp.backward()
    opt_p.step()
    opt_m.zero_grad()
    lm.backward()
    opt_m.step()


def _phase1(t, policy, model, cfg: CausalConfig, trainer: Trainer) -> list[dict]:
    n = len(t["y"])
    split = torch.randperm(n, generator=torch.Generator().manual_seed(cfg.seed + 1), device="cpu")
    n_val = max(1, int(cfg.val_fraction * n)) if n > 20 else 0
    val, train = split[:n_val], split[n_val:]
    delta = t["s_next"] - t["s"]
    opt_p = torch.optim.Adam(policy.parameters(), lr=cfg.policy_lr)
    opt_m = torch.optim.Adam(model.parameters(), lr=cfg.model_lr)

    def losses(idx):
        return phase1_losses(policy, model, t["s"][idx], t["x"][idx], delta[idx])

    def epoch(_: int) -> dict[str, float]:
        tot_p = tot_m = 0.0
        batches = minibatches(len(train), cfg.batch_size, trainer.generator)
        for b in batches:
            lp, lm = losses(train[b])
            phase1_step(opt_p, opt_m, lp, lm)
            tot_p, tot_m = tot_p + lp.item(), tot_m + lm.item()
        with torch.no_grad():
            vp, vm = losses(val if n_val else train)
        return {
            "policy_nll": tot_p / len(batches),
            "model_nll": tot_m / len(batches),
            "val_policy_nll": vp.item(),
            "val_model_nll": vm.item(),
        }

    phase = Phase(
        "phase1_models",
        cfg.model_epochs,
        {"policy": policy, "model": model},
        {"policy": opt_p, "model": opt_m},
        epoch,
        select={"policy": "val_policy_nll", "model": "val_model_nll"},
    )
    return trainer.run(phase)


CLAMPS = ("taken_at_min", "taken_at_max", "alternatives_at_min", "alternatives_at_max")
"""the clamps of p's log densities whose hits a fit counts (see :func:`relative_density`)"""


def _pushed_alternatives(mu, log_std, x, cfg: CausalConfig, gen: torch.Generator):
    """(K, B, a) alternatives drawn from the policy, pushed out of the taken action's box."""
    eps = torch.randn((cfg.n_alternatives, *mu.shape), generator=gen, device=gen.device)
    x_alt = torch.tanh(mu + log_std.exp() * eps.to(mu.device))
    gap = x_alt - x
    # NOTE: the road not taken must differ from the taken action: an alternative
    # within min_action_gap of it (in any dim) is pushed out to the gap, away
    # from it (upwards on a tie), then clipped to the action bounds.
    push = torch.where(gap >= 0, 1.0, -1.0) * cfg.min_action_gap
    return torch.where(gap.abs() < cfg.min_action_gap, x + push, x_alt).clamp(-1.0, 1.0)


@torch.no_grad()
def relative_density(policy, s, x, cfg: CausalConfig, gen: torch.Generator):
    """``(p, x_alt, hits)`` for a batch under the paper's rule: the taken action's relative
    density, the K pushed alternatives (K, B, a) and how many log densities sat at each
    clamp (:data:`CLAMPS`)."""
    mu, log_std = policy.dist(s)
    lo, hi = cfg.log_density_min, cfg.log_density_max
    lp_taken = policy.log_prob_from(mu, log_std, x)
    x_alt = _pushed_alternatives(mu, log_std, x, cfg, gen)
    lp_alt = policy.log_prob_from(mu, log_std, x_alt)  # (K, B)
    if cfg.alternatives_clamp == "mean":  # the authors' order: one clamped value a state
        clamped = lp_alt.mean(0)
        lp_rest = clamped.clamp(lo, hi)
    else:  # "each": K clamped values a state, then their mean
        clamped = lp_alt
        lp_rest = lp_alt.clamp(lo, hi).mean(0)
    raw = (lp_taken <= lo, lp_taken >= hi, clamped <= lo, clamped >= hi)
    hits = dict(zip(CLAMPS, (int(h.sum()) for h in raw), strict=True))
    # p = exp(lp) / (exp(lp) + exp(mean_k lp_k)), computed stably as a sigmoid.
    p = torch.sigmoid(lp_taken.clamp(lo, hi) - lp_rest)
    return p, x_alt, hits


@torch.no_grad()
def data_weight(policy, s, x, cfg: CausalConfig, gen: torch.Generator):
    """``(p, x_alt, hits)`` for a batch under ``cfg.propensity``: the data branch's weight,
    the K pushed alternatives (K, B, a) and the clamp hits (:data:`CLAMPS`; all 0 for
    ``box``, which clamps no log density). Both rules draw the same alternatives."""
    if cfg.propensity == "paper":
        return relative_density(policy, s, x, cfg, gen)
    mu, log_std = policy.dist(s)
    x_alt = _pushed_alternatives(mu, log_std, x, cfg, gen)
    p = policy.box_mass_from(mu, log_std, x, cfg.min_action_gap)
    return p, x_alt, dict.fromkeys(CLAMPS, 0)


def _alternative_states(model, s, x_alt, gen: torch.Generator) -> torch.Tensor:
    """(B, K, d) next states of the alternatives (K, B, a), drawn from the model."""
    s_rep = s.expand(x_alt.shape[0], *s.shape)
    d_mu, d_log_std = model.dist(torch.cat([s_rep, x_alt], -1))
    noise = torch.randn(d_mu.shape, generator=gen, device=gen.device).to(d_mu.device)
    return (s_rep + d_mu + d_log_std.exp() * noise).transpose(0, 1)


@torch.no_grad()
def alternatives(policy, model, s, x, cfg: CausalConfig, gen: torch.Generator):
    """``(p, s_alt)`` for a batch: the relative density and the K alternatives' next states."""
    p, x_alt, _ = data_weight(policy, s, x, cfg, gen)
    return p, _alternative_states(model, s, x_alt, gen)  # (B,), (B, K, d)


@torch.no_grad()
def prepare_targets(policy, model, t, cfg: CausalConfig, chunk: int = 8192) -> Prepared:
    """Everything phase 2 needs from the frozen models, for the whole dataset, once."""
    gen = torch.Generator().manual_seed(cfg.seed + 2)  # own stream: resumes draw the same
    ps, alts, hits = [], [], dict.fromkeys(CLAMPS, 0)
    for i in range(0, len(t["y"]), chunk):
        sl = slice(i, i + chunk)
        p, x_alt, h = data_weight(policy, t["s"][sl], t["x"][sl], cfg, gen)
        alts.append(_alternative_states(model, t["s"][sl], x_alt, gen))
        ps.append(p)
        hits = {k: hits[k] + h[k] for k in CLAMPS}
    return Prepared(
        p=torch.cat(ps),
        s_alt=torch.cat(alts),
        s_next=bootstrap_states(model, t),
        clamp_hits=hits,
    )


@torch.no_grad()
def propensity(policy, t, cfg: CausalConfig, prep: Prepared | None, chunk: int = 8192) -> dict:
    """The checkpoint's record of p (:func:`potentials.informativeness.propensity_record`):
    from ``prep`` when the targets were prepared, else from one pass of fresh draws."""
    from potentials.informativeness import propensity_record

    if prep is None:
        gen = torch.Generator().manual_seed(cfg.seed + 2)
        parts = [
            data_weight(policy, t["s"][i : i + chunk], t["x"][i : i + chunk], cfg, gen)
            for i in range(0, len(t["y"]), chunk)
        ]
        p = torch.cat([q for q, _, _ in parts])
        hits = {k: sum(h[k] for _, _, h in parts) for k in CLAMPS}
    else:
        p, hits = prep.p, prep.clamp_hits or {}
    n = len(p)
    per_state = cfg.alternatives_clamp == "mean"  # one clamped value a state, else K
    record = propensity_record(p.cpu().numpy(), hits, n, n if per_state else n * cfg.n_alternatives)
    if cfg.propensity == "paper":
        record["alternatives_clamp"] = cfg.alternatives_clamp
    return {**record, "rule": cfg.propensity}


@torch.no_grad()
def bootstrap_states(model, t) -> torch.Tensor:
    """The next state each step bootstraps from: on a truncated (not terminated) step the
    model's predicted next state (the authors' choice), else the logged one."""
    trunc = t["truncated"] & ~t["terminated"]
    s_next = t["s_next"].clone()
    if trunc.any():
        d_mu, _ = model.dist(torch.cat([t["s"][trunc], t["x"][trunc]], -1))
        s_next[trunc] = t["s"][trunc] + d_mu
    return s_next


def _target(target_v, prep_p, s_alt, s_next, y, done, b, vmin, vmax, cfg: CausalConfig):
    bsz, k, d = s_alt.shape
    rows = torch.cat([s_next, s_alt.reshape(bsz * k, d)])
    v = target_v(rows, dtype=torch.bfloat16) if cfg.bf16_targets else target_v(rows)
    v = v.min(0).values.clamp(vmin, vmax)  # twin min
    v_next, v_alt = v[:bsz], v[bsz:].reshape(bsz, k)
    v_not = torch.maximum(v_alt.max(1).values, v_next)
    cont = cfg.gamma * (1.0 - done)
    target = prep_p * (y + cont * v_next) + (1 - prep_p) * (b + cont * v_not)
    return target.clamp(vmin, vmax)


_Batch = Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor, torch.Tensor]]


def _batch_inputs(
    t: dict[str, torch.Tensor],
    prep: Prepared | None,
    cfg: CausalConfig,
    trainer: Trainer,
    models: tuple[TanhGaussian, TanhGaussian] | None,
) -> _Batch:
    """``idx -> (p, s_alt, s_next)`` of a minibatch: rows of ``prep``, or (``prep`` None)
    fresh draws from ``models`` through the trainer's generator."""
    if prep is not None:
        return lambda idx: (prep.p[idx], prep.s_alt[idx], prep.s_next[idx])
    if models is None:  # a caller's bug: fit_causal passes both
        raise TypeError("fit_value needs prep or models (fresh alternatives draw from them).")
    policy, model = models
    s_boot = bootstrap_states(model, t)

    def fresh(idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        # Fresh draws from the trainer's generator: resumable like everything else.
        p, s_alt = alternatives(policy, model, t["s"][idx], t["x"][idx], cfg, trainer.generator)
        return p, s_alt, s_boot[idx]

    return fresh


def bound_in_reward_units(
    mean_value: float, reward_scale: tuple[float, float], gamma: float
) -> float:
    """Phase 2's logged ``mean_value`` (normalised) in the data's reward units:
    ``std * v + mean / (1 - gamma)`` with ``reward_scale = (mean, std)``.

        >>> bound_in_reward_units(2.0, (1.0, 3.0), 0.5)
        8.0
    """
    mean, std = reward_scale
    return std * mean_value + mean / (1 - gamma)


def plateaued(
    history: list[dict[str, float]], cfg: CausalConfig, reward_scale: tuple[float, float]
) -> bool:
    """True once phase 2's mean bound moved by at most ``cfg.stop_tolerance`` of itself over
    the last ``cfg.stop_window`` epochs, in reward units (``reward_scale`` = the data's
    reward (mean, std): a normalised value v is ``std * v + mean / (1 - gamma)`` there).

    Example:
        >>> cfg = CausalConfig(stop_tolerance=0.01, stop_window=2)
        >>> rows = [{"mean_value": v} for v in (1.0, 2.0, 2.5, 2.51)]
        >>> plateaued(rows[:3], cfg, (0.0, 1.0)), plateaued(rows, cfg, (0.0, 1.0))
        (False, False)
        >>> plateaued(rows + [{"mean_value": 2.52}], cfg, (0.0, 1.0))  # 2.5 -> 2.52: 0.8%
        True
    """
    w = cfg.stop_window
    if cfg.stop_tolerance <= 0 or len(history) <= w:
        return False
    old, new = (
        bound_in_reward_units(history[i]["mean_value"], reward_scale, cfg.gamma)
        for i in (-1 - w, -1)
    )
    return abs(new - old) <= cfg.stop_tolerance * abs(old)  # NaN: False, training goes on


def fit_value(
    t: dict[str, torch.Tensor],
    prep: Prepared | None,
    cfg: CausalConfig,
    trainer: Trainer,
    b: float,
    vmin: float,
    vmax: float,
    models: tuple[TanhGaussian, TanhGaussian] | None = None,
    reward_scale: tuple[float, float] = (0.0, 1.0),
) -> tuple[HeadsMLP, list[dict]]:
    """Phase 2: twin value networks onto the causal Bellman target.

    ``prep`` holds the precomputed model outputs; with ``fresh_alternatives``
    they are drawn per batch from ``models`` instead (reference path).
    ``reward_scale`` (the data's reward mean and std) puts the early stop's mean bound
    in reward units (:func:`plateaued`).
    """
    torch.manual_seed(cfg.seed + 3)  # network init
    d = t["s"].shape[1]
    v = HeadsMLP(d, 2, cfg.hidden, cfg.value_layers)
    v_target = HeadsMLP(d, 2, cfg.hidden, cfg.value_layers)
    v_target.load_state_dict(v.state_dict())
    v_target.requires_grad_(False)
    opt = torch.optim.Adam(v.parameters(), lr=cfg.value_lr, weight_decay=cfg.weight_decay)
    done = t["terminated"].float()
    n = len(t["y"])
    n_batches = (n + cfg.batch_size - 1) // cfg.batch_size
    targets_of = _batch_inputs(t, prep, cfg, trainer, models)

    def epoch(ep: int) -> dict[str, float]:
        tot, v_mean = 0.0, 0.0
        for i, idx in enumerate(minibatches(n, cfg.batch_size, trainer.generator)):
            p, s_alt, s_next = targets_of(idx)
            with torch.no_grad():
                y_t = _target(
                    v_target, p, s_alt, s_next, t["y"][idx], done[idx], b, vmin, vmax, cfg
                )
            pred = v(t["s"][idx])  # (2, B)
            loss = 0.5 * (pred - y_t).pow(2).mean(1).sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
            if (ep * n_batches + i + 1) % cfg.target_update_every == 0:
                polyak_update(v_target, v, cfg.tau)
            tot += loss.item()
            v_mean += pred.detach().min(0).values.mean().item()
        return {"value_loss": tot / n_batches, "mean_value": v_mean / n_batches}

    phase = Phase(
        "phase2_value",
        cfg.value_epochs,
        {"v": v, "v_target": v_target},
        {"v": opt},
        epoch,
        stop=functools.partial(plateaued, cfg=cfg, reward_scale=reward_scale),
    )
    return v, trainer.run(phase)


def fit_causal(
    arrays: OfflineArrays,
    cfg: CausalConfig,
    run_dir: str | Path,
    progress: bool = True,
    reward_bound: float | None = None,
    reward_scale: RewardScale | None = None,
) -> FitOutput:
    """Both phases on normalised arrays.

    ``reward_bound`` is ``b`` in the arrays' (normalised) units; default: max ``y``.
    ``reward_scale``, the rewards' normalisation, measures the early stop
    (``cfg.stop_tolerance``) in reward units; without it, in the arrays' units.
    """
    torch.manual_seed(cfg.seed)
    t = arrays.tensors()
    trainer = Trainer.for_fit(run_dir, cfg, arrays, progress, "value_epochs")
    policy, model = _models(t["s"].shape[1], t["x"].shape[1], cfg)
    hist1 = _phase1(t, policy, model, cfg, trainer)
    policy.requires_grad_(False)
    model.requires_grad_(False)
    y = t["y"]
    b = float(y.max()) if reward_bound is None else float(reward_bound)
    vmin, vmax = float(y.min()) / (1 - cfg.gamma), max(b, float(y.max())) / (1 - cfg.gamma)
    prep = None if cfg.fresh_alternatives else prepare_targets(policy, model, t, cfg)
    scale = (0.0, 1.0) if reward_scale is None else (reward_scale.mean, reward_scale.std)
    v, hist2 = fit_value(
        t, prep, cfg, trainer, b, vmin, vmax, models=(policy, model), reward_scale=scale
    )
    return FitOutput(
        tensors=v.export(["v0", "v1"]),
        network={"heads": ["v0", "v1"], "reduce": "min", "clip": [vmin, vmax]},
        history={"phase1_models": hist1, "phase2_value": hist2},
        extras={"b": b, "clip": [vmin, vmax], "value": v, "policy": policy, "model": model},
        records={"propensity": propensity(policy, t, cfg, prep)},
    )
