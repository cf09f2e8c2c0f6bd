"""What would speed the causal fit's phase 1 step? Adam's kernel and the backward passes.

    python benchmarks/phase1_step_layout.py [--rounds 5] [--steps 30] [--out FILE]

Issue 21 asks phase 1 (the behaviour policy and the state-difference model) for 3x the
authors' code per CPU-second; it measured 2.44x (`docs/performance.md`). One phase 1
step of ``potentials.causal._phase1`` (Hopper-mask2 sizes: 10 state and 3 action dims,
batch 1028, both nets 3x128) is timed as the fit runs it (two Adams in their default
per-tensor loop, one backward each) against three alternatives in interleaved rounds of
CPU time, one thread: ``fused=True`` Adam, one backward of the summed losses (the nets
share no parameter, so each gets its own gradient), and both. After the timing it says
whether each variant's weights are bit-identical to the fit's after the same steps
(a change that is not would change every fit's numbers).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import torch
from interleaved import emit, interleaved_ms, ratio_table  # benchmarks/ is the script's dir

from confounded_envs.provenance import machine
from potentials.causal import CausalConfig, phase1_losses, phase1_step
from potentials.nets import TanhGaussian

STATE, ACTION, ROWS = 10, 3, 20_000
FIT = "the fit's step (two Adams, two backwards)"
VARIANTS = {
    FIT: ({}, False),
    "fused Adam": ({"fused": True}, False),
    "one backward": ({}, True),
    "fused Adam, one backward": ({"fused": True}, True),
}


def _data(cfg: CausalConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    s = torch.randn(ROWS, STATE, generator=g)
    x = torch.rand(ROWS, ACTION, generator=g) * 1.8 - 0.9
    delta = 0.1 * torch.randn(ROWS, STATE, generator=g)
    idx = torch.randint(0, ROWS, (cfg.batch_size,), generator=g)  # one minibatch, reused
    return s[idx], x[idx], delta[idx]


def make_step(cfg: CausalConfig, adam: dict, one_backward: bool) -> tuple[Callable, list]:
    """A phase 1 step as ``potentials.causal._phase1`` takes it (its own losses and step
    functions), or a variant; the nets."""
    torch.manual_seed(0)  # every variant starts from the same weights
    policy = TanhGaussian(STATE, ACTION, cfg.hidden, cfg.model_layers, squash=True)
    model = TanhGaussian(STATE + ACTION, STATE, cfg.hidden, cfg.model_layers, squash=False)
    opt_p = torch.optim.Adam(policy.parameters(), lr=cfg.policy_lr, **adam)
    opt_m = torch.optim.Adam(model.parameters(), lr=cfg.model_lr, **adam)
    s, x, delta = _data(cfg)

    def step() -> None:
        lp, lm = phase1_losses(policy, model, s, x, delta)
        if one_backward:
            opt_p.zero_grad()
            opt_m.zero_grad()
            (lp + lm).backward()
            opt_p.step()
            opt_m.step()
        else:
            phase1_step(opt_p, opt_m, lp, lm)  # the fit's own
        lp.item(), lm.item()  # the fit logs both every step

    return step, [policy, model]


def _same_weights(nets_a: list, nets_b: list) -> str:
    pairs = [
        (p, q)
        for a, b in zip(nets_a, nets_b, strict=True)
        for p, q in zip(a.parameters(), b.parameters(), strict=True)
    ]
    if all(torch.equal(p, q) for p, q in pairs):
        return "bit-identical"
    return f"differ (max {max(float((p - q).detach().abs().max()) for p, q in pairs):.1e})"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--out", type=Path, help="also write the table here (markdown)")
    args = p.parse_args()
    torch.set_num_threads(1)
    cfg = CausalConfig()
    steps = {name: make_step(cfg, *v) for name, v in VARIANTS.items()}
    ms = interleaved_ms({k: v[0] for k, v in steps.items()}, args.rounds, args.steps)
    # Fresh copies take the same number of steps each, then their weights are compared.
    fresh = {name: make_step(cfg, *v) for name, v in VARIANTS.items()}
    for step, _ in fresh.values():
        for _ in range(10):
            step()
    same = {name: _same_weights(fresh[FIT][1], nets) for name, (_, nets) in fresh.items()}
    emit([
        f"`python benchmarks/phase1_step_layout.py --rounds {args.rounds} --steps "
        f"{args.steps}` on {machine()}, torch {torch.__version__}, one thread, CPU time; "
        f"batch {cfg.batch_size}, policy and model {cfg.model_layers}x{cfg.hidden}.",
        "",
        ratio_table(ms, FIT, "ms per step"),
        "",
        "Weights after 10 steps, against the fit's: "
        + "; ".join(f"{name}: {v}" for name, v in same.items() if name != FIT) + ".",
    ], args.out)  # fmt: skip


if __name__ == "__main__":
    main()
