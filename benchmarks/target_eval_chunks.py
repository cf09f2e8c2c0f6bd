"""The causal target's value-net evaluation: whole or in row chunks, plain or transposed
output layer, interleaved.

    python benchmarks/target_eval_chunks.py [--rounds 5] [--reps 10]

Phase 2 of the causal fit evaluates the twin target nets (4 x 128, Hopper-mask2's 10
state dims) on (1 + K) x batch = 26 x 1028 rows every step, without grad.
``potentials.nets.EVAL_CHUNK`` makes a no-grad ``HeadsMLP`` call take the rows in pieces
(with in-place ReLUs), and ``potentials.nets.TRANSPOSED_OUTPUT`` computes the scalar
output layer as ``(w^T h^T)``; this times each chunk size (with the transposed output)
and the whole batch and the default chunk with the plain output, against the default
chunk with the plain output (the code before the transposed layer), in a shuffled order
each round, CPU time of one thread, and prints the median time and the median of the
per-round ratios to that. (The whole batch's time varies between runs here, 100-210 ms:
its 27 MB activations are allocated afresh every call.)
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
BASE = (1024, False)  # the code before the transposed output layer
VARIANTS = ((0, False), BASE, *((c, True) for c in CHUNKS))


def _time(x: torch.Tensor, net: nets.HeadsMLP, variant: tuple[int, bool], reps: int) -> float:
    nets.EVAL_CHUNK, nets.TRANSPOSED_OUTPUT = variant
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
    defaults = nets.EVAL_CHUNK, nets.TRANSPOSED_OUTPUT
    times: dict[tuple[int, bool], list[float]] = {v: [] for v in VARIANTS}
    rng = random.Random(0)
    for _ in range(args.rounds):
        order = list(VARIANTS)
        rng.shuffle(order)
        for v in order:
            times[v].append(_time(x, net, v, args.reps))
    nets.EVAL_CHUNK, nets.TRANSPOSED_OUTPUT = defaults
    head = f"speed-up, median of {args.rounds} rounds [range]"
    print(f"| EVAL_CHUNK | output layer | ms a call | {head} |")
    print("|---:|---|---:|---:|")
    for v in VARIANTS:
        ratios = [w / t for w, t in zip(times[BASE], times[v], strict=True)]
        ms, ratio = statistics.median(times[v]) * 1e3, statistics.median(ratios)
        layout = "transposed" if v[1] else "plain"
        print(
            f"| {v[0] or 'whole'} | {layout} | {ms:.1f} | "
            f"{ratio:.2f} [{min(ratios):.2f}, {max(ratios):.2f}] |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
