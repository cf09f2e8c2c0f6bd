"""What sets the causal fit's p: the behaviour policy's spread, the clamp, the push.

    python benchmarks/propensity_mechanism.py [--states 20000] [--out FILE.md]

The causal target weighs the data's branch by ``p`` and the optimistic branch by
``1 - p`` (``potentials/causal.py``), with the paper's rule
``p = sigmoid(log pi(x|s) - mean_k log pi(x_k|s))``: the taken action's log density
against the mean of ``K`` alternatives drawn from the same fitted policy. This script
computes p with the fit's own function (:func:`potentials.causal.relative_density`) for
a policy of fixed spread ``sigma`` (every state alike, mean 0, Hopper's 3 action dims),
the taken action drawn from the policy itself (as the data's actions are, when the
policy fits them), under three settings:

- ``paper``: the fit's defaults (log densities clamped to [-50, -0.01], alternatives
  pushed at least ``min_action_gap = 0.1`` from the taken action in every dim);
- ``no clamp``: the upper clamp lifted to +50;
- ``no clamp, no push``: that, and ``min_action_gap = 0``.

What it shows (docs/informativeness.md derives it): without clamp and push, p does not
depend on sigma at all (``log pi(x) - log pi(x_k) = -(|e|^2 - |e_k|^2) / 2`` for the
standard normal draws ``e``, ``e_k``, up to the tanh Jacobian), and its median is about
``sigmoid((a - median chi^2_a) / 2)``, 0.58 for ``a = 3``. The upper clamp at -0.01 puts
every log density of a policy narrower than about ``1 / sqrt(2 pi)`` a dim at the clamp,
so p is exactly 0.5 there; the push lowers the alternatives' densities when sigma is
near the gap, which raises p.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from datetime import date
from pathlib import Path

import numpy as np
import torch
from scipy import stats

from potentials.causal import CausalConfig, relative_density
from potentials.nets import TanhGaussian

ACT_DIM = 3  # Hopper's actions
SIGMAS = (0.02, 0.05, 0.1, 0.2, 0.4, 0.7, 1.0)
SETTINGS = {
    "paper": {},  # the alternatives' mean clamped (the authors' order, the default)
    "paper, each clamped": {"alternatives_clamp": "each"},  # the packaged fits' order
    "no clamp": {"log_density_max": 50.0},
    "no clamp, no push": {"log_density_max": 50.0, "min_action_gap": 0.0},
}


class FixedPolicy(TanhGaussian):
    """The fit's tanh-Gaussian with a fixed mean and spread in every state."""

    def __init__(self, sigma: float, mean: float = 0.0, act_dim: int = ACT_DIM):
        super().__init__(1, act_dim, 8, 1, squash=True)
        self.mu, self.log_sigma = float(mean), float(np.log(sigma))

    def dist(self, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        shape = (c.shape[0], self.out_dim)
        return torch.full(shape, self.mu), torch.full(shape, self.log_sigma)


def p_of(sigma: float, cfg: CausalConfig, n: int, seed: int = 0, mean: float = 0.0) -> np.ndarray:
    """p for ``n`` states of a policy of spread ``sigma``, actions drawn from it."""
    policy = FixedPolicy(sigma, mean)
    gen = torch.Generator().manual_seed(seed)
    s = torch.zeros(n, 1)
    x, _ = policy.sample(s, generator=gen)
    p, _, _ = relative_density(policy, s, x, cfg, gen)
    return p.numpy()


def box_mass(
    sigma: float, cfg: CausalConfig, n: int, seed: int = 0, mean: float = 0.0
) -> np.ndarray:
    """Theorem 1's weight read for a continuous policy: the probability that the policy's
    action falls within ``min_action_gap`` of the taken one in every dim (the box the push
    keeps the alternatives out of), for ``n`` taken actions drawn from the policy."""
    policy = FixedPolicy(sigma, mean)
    gen = torch.Generator().manual_seed(seed)
    x, _ = policy.sample(torch.zeros(n, 1), generator=gen)
    lo = torch.atanh((x - cfg.min_action_gap).clamp(-1 + 1e-6, 1 - 1e-6))
    hi = torch.atanh((x + cfg.min_action_gap).clamp(-1 + 1e-6, 1 - 1e-6))
    normal = torch.distributions.Normal(mean, sigma)
    return (normal.cdf(hi) - normal.cdf(lo)).prod(-1).numpy()


def unclamped_median(a: int = ACT_DIM, k: int = 25, n: int = 200_000, seed: int = 1) -> float:
    """The median of ``sigmoid(-(|e|^2 - mean_k |e_k|^2) / 2)`` (no clamp, no push, no tanh)."""
    rng = np.random.default_rng(seed)
    e = rng.chisquare(a, n)
    ek = rng.chisquare(a, (k, n)).mean(0)
    return float(np.median(1 / (1 + np.exp((e - ek) / 2))))


def box_rows(cfg: CausalConfig, n: int) -> list[str]:
    rows = []
    for sigma in SIGMAS:
        m, p = box_mass(sigma, cfg, n), p_of(sigma, cfg, n)
        q = np.quantile(m, [0.1, 0.5, 0.9])
        rows.append(f"| {sigma:g} | {q[0]:.3f} | {q[1]:.3f} | {q[2]:.3f} | "
                    f"{np.median(p):.3f} | {np.mean(p > m):.1%} |")  # fmt: skip
    return rows


def table(n: int) -> str:
    base = CausalConfig()
    rows = []
    for name, over in SETTINGS.items():
        cfg = replace(base, **over)
        for sigma in SIGMAS:
            p = p_of(sigma, cfg, n)
            q = np.quantile(p, [0.1, 0.5, 0.9])
            at_half = float(np.mean(np.isclose(p, 0.5, atol=1e-6)))
            rows.append(f"| {name} | {sigma:g} | {q[0]:.3f} | {q[1]:.3f} | {q[2]:.3f} | "
                        f"{p.mean():.3f} | {at_half:.1%} |")  # fmt: skip
    chi = stats.chi2.median(ACT_DIM)
    return "\n".join([
        f"# What sets p (the causal fit's relative density), {date.today()}",
        "",
        f"`python benchmarks/propensity_mechanism.py --states {n}`: p from "
        "`potentials.causal.relative_density` for a tanh-Gaussian policy of fixed spread "
        f"sigma (mean 0, {ACT_DIM} action dims, K = {base.n_alternatives}), the taken "
        f"action drawn from the policy; {n:,} states a row.",
        "",
        "| setting | sigma | p 10% | p median | p 90% | p mean | p = 0.5 exactly |",
        "|---|---:|---:|---:|---:|---:|---:|",
        *rows,
        "",
        f"Theorem 1's weight read as the policy's mass in the box of radius "
        f"min_action_gap = {base.min_action_gap} around the taken action (every dim):",
        "",
        "| sigma | box mass 10% | median | 90% | paper's p median | p > box mass |",
        "|---:|---:|---:|---:|---:|---:|",
        *box_rows(base, n),
        "",
        f"Without clamp and push (and the tanh), the median is "
        f"{unclamped_median():.3f} (Monte Carlo of the formula; "
        f"sigmoid((a - median chi2_a)/2) = {1 / (1 + np.exp((chi - ACT_DIM) / 2)):.3f} "
        "ignores the spread of the alternatives' mean), whatever sigma.",
        "",
    ])  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--states", type=int, default=20_000, help="states a row")
    parser.add_argument("--out", type=Path, default=None, help="also write the table here")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    text = table(args.states)
    print(text)
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
