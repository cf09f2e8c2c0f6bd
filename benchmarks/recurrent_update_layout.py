"""Does the recurrent engine gain from running its three encoders apart?

    python benchmarks/recurrent_update_layout.py [--rounds 4] [--updates 20] [--out FILE]

Until 2026-12-18 :meth:`RecurrentSAC.update` ran the actor's, the critic's and the
target's GRU encoders as one stack (one matmul a step for all three). Then both
backward passes (critic, then actor) run through all three encoders' recurrence, and
the target's pass is recorded for autograd though it needs none. The engine now runs
them apart, the target's under ``no_grad``. This times whole updates (the Hopper-mask2
plan's unit of 2 seeds, 16 segments of 50 steps, actor every 2nd update, 256x256
heads) with each layout in interleaved rounds of CPU time, one thread, checks that both
give the same losses, and prints the medians and the ratio.
"""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator
from pathlib import Path

import torch
from interleaved import emit, interleaved_ms, ratio_table  # benchmarks/ is the script's dir

from confounded_envs.benchmark.engines.batched.sac import SACHyper
from confounded_envs.benchmark.engines.recurrent import sac as recurrent_sac
from confounded_envs.benchmark.engines.recurrent.nets import encode
from confounded_envs.benchmark.engines.recurrent.sac import RecurrentSAC
from confounded_envs.provenance import machine

OBS, ACT, SEEDS, SEGMENTS, LENGTH = 10, 3, [0, 1], 16, 50
ENGINE, STACKED = "apart, target under no_grad (the engine)", "one stack of three (before)"


class Stacked(RecurrentSAC):
    """The engine's update with its encoders as one stack, as it was before."""

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        ha, hc, ht = encode(
            [self.actor.encoder, self.critic.encoder, self.critic_target.encoder], x
        )
        return ha, hc, ht

    def update(self, batch, mask):
        with _retained_graph():  # the actor's backward goes through the shared stack again
            return super().update(batch, mask)


@contextlib.contextmanager
def _retained_graph() -> Iterator[None]:
    real = recurrent_sac.descend

    def descend(opt: torch.optim.Optimizer, loss: torch.Tensor) -> None:
        opt.zero_grad(set_to_none=True)
        loss.sum().backward(retain_graph=True)
        opt.step()

    recurrent_sac.descend = descend
    try:
        yield
    finally:
        recurrent_sac.descend = real


def _batch() -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    g, shape = torch.Generator().manual_seed(0), (len(SEEDS), SEGMENTS, LENGTH)
    batch = {
        "obs": torch.randn(*shape, OBS, generator=g),
        "next_obs": torch.randn(*shape, OBS, generator=g),
        "action": torch.rand(*shape, ACT, generator=g) * 2 - 1,
        "prev_action": torch.rand(*shape, ACT, generator=g) * 2 - 1,
        "reward": torch.randn(*shape, generator=g),
        "prev_reward": torch.randn(*shape, generator=g),
        "terminated": (torch.rand(*shape, generator=g) < 0.01).float(),
    }
    mask = torch.ones(*shape, dtype=torch.bool)
    mask[:, ::2, LENGTH // 2 :] = False  # every other segment cut mid-way, as episodes end
    return batch, mask


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=4)
    p.add_argument("--updates", type=int, default=20)
    p.add_argument("--out", type=Path, help="also write the table here (markdown)")
    args = p.parse_args()
    torch.set_num_threads(1)
    hyper = SACHyper(policy_frequency=2)
    batch, mask = _batch()
    a, b = RecurrentSAC(OBS, ACT, SEEDS, hyper), Stacked(OBS, ACT, SEEDS, hyper)
    for _ in range(2):  # the same losses (the actor's on the first) from the same start
        la, lb = a.update(batch, mask), b.update(batch, mask)
        for k in la:
            torch.testing.assert_close(la[k], lb[k], rtol=1e-5, atol=1e-6)
    ms = interleaved_ms(
        {ENGINE: lambda: a.update(batch, mask), STACKED: lambda: b.update(batch, mask)},
        args.rounds,
        args.updates,
    )
    emit([
        f"`python benchmarks/recurrent_update_layout.py --rounds {args.rounds} --updates "
        f"{args.updates}` on {machine()}, torch {torch.__version__}, one thread, CPU time; "
        "the same losses checked first.",
        "",
        ratio_table(ms, STACKED, f"ms per update ({len(SEEDS)} seeds)"),
    ], args.out)  # fmt: skip


if __name__ == "__main__":
    main()
