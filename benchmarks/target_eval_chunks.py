"""The causal target's value-net evaluation, whole against in row chunks, interleaved.

    python benchmarks/target_eval_chunks.py [--rounds 5] [--reps 10]

Phase 2 of the causal fit evaluates the twin target nets (4 x 128, Hopper-mask2's 10
state dims) on (1 + K) x batch = 26 x 1028 rows every step, without grad.
``potentials.nets.EVAL_CHUNK`` makes a no-grad ``HeadsMLP`` call take the rows in pieces
(with in-place ReLUs); this times each chunk size against the whole batch (0), in a
shuffled order each round, CPU time of one thread, and prints the median time and the
median of the per-round ratios to the whole batch.
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys
import time

import torch

from potentials import nets

CHUNKS = (0, 512, 1024, 2048, 4096)


def _time(x: torch.Tensor, net: nets.HeadsMLP, chunk: int, reps: int) -> float:
    nets.EVAL_CHUNK = chunk
    with torch.no_grad():
        net(x)
        t = time.process_time()
        for _ in range(reps):
            net(x)
    return (time.process_time() - t) / reps


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--reps", type=int, default=10)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    net, x = nets.HeadsMLP(10, 2, 128, 4), torch.randn(26 * 1028, 10)
    times: dict[int, list[float]] = {c: [] for c in CHUNKS}
    rng = random.Random(0)
    for _ in range(args.rounds):
        order = list(CHUNKS)
        rng.shuffle(order)
        for c in order:
            times[c].append(_time(x, net, c, args.reps))
    print(f"| EVAL_CHUNK | ms a call | speed-up, median of {args.rounds} rounds [range] |")
    print("|---:|---:|---:|")
    for c in CHUNKS:
        ratios = [w / t for w, t in zip(times[0], times[c], strict=True)]
        ms, ratio = statistics.median(times[c]) * 1e3, statistics.median(ratios)
        print(f"| {c or 'whole'} | {ms:.1f} | {ratio:.2f} [{min(ratios):.2f}, {max(ratios):.2f}] |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
