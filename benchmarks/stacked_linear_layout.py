"""Would the batched engine gain from computing its narrow layers transposed?

    python benchmarks/stacked_linear_layout.py [--rounds 4] [--updates 20]

The critic's 256->1 output and the actor's 256->6 head run as ``baddbmm`` at a few
GFLOP/s (a GEMM with N = 1 or 6); as ``(W^T x^T)^T`` they are several times faster on
their own. This times whole :meth:`BatchedSAC.update` calls (5 seeds, batch 512,
Hopper-mask2's sizes, actor every 2nd update) with each layout, in interleaved rounds of
CPU time, one thread, and prints the medians and the ratio. The engine is not changed by
it: the layout is patched in for the timing only.
"""

from __future__ import annotations

import argparse

import torch
from interleaved import interleaved_ms, ratio_table  # benchmarks/ is the script's dir

from confounded_envs.benchmark.engines.batched import nets
from confounded_envs.benchmark.engines.batched.sac import BatchedSAC, SACHyper

PLAIN = nets.StackedLinear.forward


def transposed_narrow(self: nets.StackedLinear, x: torch.Tensor) -> torch.Tensor:
    """``baddbmm`` as the engine has it, but ``(W^T x^T)^T`` for fan-out <= 8."""
    w, b = self.weight.flatten(0, -3), self.bias.flatten(0, -3)
    if w.shape[-1] > 8:
        return torch.baddbmm(b, x, w)
    xt, wt, bt = x.transpose(1, 2), w.transpose(1, 2), b.transpose(1, 2)
    return torch.baddbmm(bt, wt, xt).transpose(1, 2)


def _batch(n: int, b: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return {
        "obs": torch.randn(n, b, 10, generator=g),
        "next_obs": torch.randn(n, b, 10, generator=g),
        "action": torch.rand(n, b, 3, generator=g) * 2 - 1,
        "reward": torch.randn(n, b, generator=g),
        "terminated": (torch.rand(n, b, generator=g) < 0.01).float(),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=4)
    p.add_argument("--updates", type=int, default=20)
    args = p.parse_args()
    torch.set_num_threads(1)
    variants = {"baddbmm (the engine)": PLAIN, "transposed narrow layers": transposed_narrow}
    sac, batch = BatchedSAC(10, 3, list(range(5)), SACHyper()), _batch(5, 512)

    def update_with(layout):
        def call() -> None:
            nets.StackedLinear.forward = layout  # type: ignore[method-assign]
            sac.update(batch)

        return call

    try:
        ms = interleaved_ms(
            {k: update_with(v) for k, v in variants.items()}, args.rounds, args.updates
        )
    finally:
        nets.StackedLinear.forward = PLAIN  # type: ignore[method-assign]
    print(ratio_table(ms, "baddbmm (the engine)", "ms per update (5 seeds)"))


if __name__ == "__main__":
    main()
