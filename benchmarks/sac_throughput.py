"""Seed-steps per CPU-second of SAC training: SB3 against the batched engine, interleaved.

    python benchmarks/sac_throughput.py [--grid paper|full|recurrent] [--rounds 3] [--steps 150]
        [--out docs/results/sac_throughput.md]

A *seed-step* is one env step plus one gradient step of one seed (what a run of N seeds
x T steps needs N x T of). Each trial times ``--steps`` training steps after a warm-up
(the buffer holds ``learning_starts`` random transitions, the nets have taken a few
updates), on full-state Hopper-v5, with the engines' own code paths: SB3's
``SplitLRSAC.learn`` and the batched engine's loop (``engines/batched/runner.py``:
act, step every seed's env, store, one stacked update). Time is the process's CPU time
with one torch thread, and every variant runs once per round in a shuffled order, so
the ratio to SB3 within a round damps the drift of a shared machine; the table gives
the median over rounds and the range of the per-round ratios.

Grids: ``paper``: N = 5, batch 512, fp32 and bf16, actor every step and every 2nd, plain
and residual (2 blocks) nets. ``full``: N = 1, 5, 10 x batch 256 and 512 x the rest.
``recurrent``: SB3, the batched engine (fp32, actor every 2nd update, plain nets) and
the recurrent engine (16 segments of 50 steps, the paper's) at N = 1 and 3; the
recurrent rows train on Hopper-mask2 (10 observation dims, method ``recurrent``), the
others on full-state Hopper (11). bf16 rows are skipped, and said to be, on a CPU
without native bf16. The GEMM ceiling
(one 256-wide layer of the batch size, fp32 and bf16) is timed the same way.
"""

from __future__ import annotations

import argparse
import itertools
import random
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from datetime import date
from pathlib import Path

import numpy as np
import torch

import confounded_envs  # noqa: F401
from confounded_envs.benchmark.config import RunConfig, SACConfig
from confounded_envs.benchmark.engines.batched import runner as batched
from confounded_envs.benchmark.engines.batched.precision import cpu_has_bf16
from confounded_envs.benchmark.engines.recurrent import runner as recurrent
from confounded_envs.benchmark.envs import make_train_env
from confounded_envs.benchmark.runner import JobContext, prepare_job
from confounded_envs.benchmark.split_lr_sac import make_sac, without_log_folder
from confounded_envs.provenance import machine

ENV, WARM = "ConfoundedHopper-v5-mask2", 600  # "full": Hopper-v5, 11 observation dims


@dataclass(frozen=True)
class Variant:
    engine: str
    n: int = 1
    batch: int = 512
    precision: str = "fp32"
    policy_frequency: int = 1
    residual_blocks: int = 0

    @property
    def name(self) -> str:
        if self.engine == "sb3":
            return f"sb3 b{self.batch}"
        if self.engine == "recurrent":
            return f"recurrent N={self.n} 16x50 pf{self.policy_frequency}"
        net = "res2" if self.residual_blocks else "plain"
        return f"batched N={self.n} b{self.batch} {self.precision} pf{self.policy_frequency} {net}"


def _sac(v: Variant) -> SACConfig:
    arch = [256] if v.residual_blocks else [256, 256]
    return SACConfig(batch_size=v.batch, learning_starts=WARM, buffer_size=100_000,
                     net_arch=arch, policy_frequency=v.policy_frequency,
                     residual_blocks=v.residual_blocks, device="cpu")  # fmt: skip


def _time_sb3(v: Variant, steps: int, out: str = "") -> float:
    cfg = RunConfig(ENV, "full", 0, sac=_sac(v))
    env = make_train_env(cfg)
    model = without_log_folder(make_sac(cfg.sac, env, 0))
    model.learn(WARM + 20)  # the buffer filled, a few updates taken
    t = time.process_time()
    model.learn(steps, reset_num_timesteps=False)
    rate = steps / (time.process_time() - t)
    env.close()
    return rate


def _time_batched(v: Variant, steps: int, out: str) -> float:
    cfgs = [RunConfig(ENV, "full", s, sac=_sac(v), engine="batched", precision=v.precision,
                      out=out, eval_every=10**9, snapshot_every=10**9, total_steps=10**9)
            for s in range(v.n)]  # fmt: skip
    applied = batched.engine_settings(v.precision, "cpu")
    jobs = [j for j in (prepare_job(c, applied) for c in cfgs) if isinstance(j, JobContext)]
    sac, members, _ = batched._setup(jobs, applied)
    for t in range(1, WARM + 21):  # the same warm-up as SB3's
        batched._step_envs(members, batched._actions(sac, members, t, WARM), t)
        if t > WARM:
            sac.update(batched._batch(sac, members, v.batch))
    start = time.process_time()
    for t in range(WARM + 21, WARM + 21 + steps):
        batched._step_envs(members, batched._actions(sac, members, t, WARM), t)
        sac.update(batched._batch(sac, members, v.batch))
    rate = steps * v.n / (time.process_time() - start)
    for j in jobs:
        j.close()
    return rate


def _time_recurrent(v: Variant, steps: int, out: str) -> float:
    cfgs = [RunConfig(ENV, "recurrent", s, sac=_sac(v), engine="recurrent", out=out,
                      eval_every=10**9, snapshot_every=10**9, total_steps=10**9)
            for s in range(v.n)]  # fmt: skip
    applied = recurrent.recurrent_settings("cpu")
    jobs = [j for j in (prepare_job(c, applied) for c in cfgs) if isinstance(j, JobContext)]
    sac, members, _ = recurrent._setup(jobs, applied)
    seq = cfgs[0].sac
    for t in range(1, WARM + 21):  # the same warm-up as the others'
        recurrent._step_envs(members, recurrent._act(sac, members, t, WARM), t)
        if t > WARM:
            sac.update(*recurrent._batch(sac, members, seq.seq_batch, seq.seq_len))
    start = time.process_time()
    for t in range(WARM + 21, WARM + 21 + steps):
        recurrent._step_envs(members, recurrent._act(sac, members, t, WARM), t)
        sac.update(*recurrent._batch(sac, members, seq.seq_batch, seq.seq_len))
    rate = steps * v.n / (time.process_time() - start)
    for j in jobs:
        j.close()
    return rate


def _gemm_gflops(batch: int, dtype: torch.dtype, reps: int = 200) -> float:
    a, w = torch.randn(batch, 256, dtype=dtype), torch.randn(256, 256, dtype=dtype)
    torch.mm(a, w)
    t = time.process_time()
    for _ in range(reps):
        torch.mm(a, w)
    return 2 * batch * 256 * 256 * reps / (time.process_time() - t) / 1e9


def variants(grid: str, bf16: bool) -> list[Variant]:
    if grid == "recurrent":
        return [Variant("sb3"), *(Variant(e, n, policy_frequency=2)
                                  for e in ("batched", "recurrent") for n in (1, 3))]  # fmt: skip
    ns, batches = ((5,), (512,)) if grid == "paper" else ((1, 5, 10), (256, 512))
    precisions = ("fp32", "bf16") if bf16 else ("fp32",)
    out = [Variant("sb3", batch=b) for b in batches]
    for n, b, p, pf, res in itertools.product(ns, batches, precisions, (1, 2), (0, 2)):
        out.append(Variant("batched", n, b, p, pf, res))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", choices=("paper", "full", "recurrent"), default="paper")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=150, help="timed training steps a trial")
    parser.add_argument("--out", default=None, help="also write the table (markdown) here")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    bf16 = cpu_has_bf16()
    vs = variants(args.grid, bf16)
    rates: dict[Variant, list[float]] = {v: [] for v in vs}
    ratios: dict[Variant, list[float]] = {v: [] for v in vs}
    gemm: dict[str, list[float]] = {"fp32": [], "bf16": []}
    rng = random.Random(0)
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            order = vs[:]
            rng.shuffle(order)
            for v in order:
                out = str(Path(tmp) / f"r{r}")
                timer = {"sb3": _time_sb3, "batched": _time_batched, "recurrent": _time_recurrent}
                steps = args.steps if v.engine == "sb3" else max(20, args.steps // v.n)
                rate = timer[v.engine](v, steps, out)  # type: ignore[operator]
                rates[v].append(rate)
                print(f"round {r}: {v.name}: {rate:.1f} seed-steps/s", file=sys.stderr)
            for b in {v.batch for v in vs}:
                ref = rates[Variant("sb3", batch=b)][-1]
                for v in vs:
                    if v.batch == b:
                        ratios[v].append(rates[v][-1] / ref)
            gemm["fp32"].append(_gemm_gflops(512, torch.float32))
            gemm["bf16"].append(_gemm_gflops(512, torch.bfloat16))
    text = _table(vs, rates, ratios, gemm, bf16, args)
    print(text)
    if args.out:
        Path(args.out).write_text(text)
    return 0


def _table(vs, rates, ratios, gemm, bf16, args) -> str:  # type: ignore[no-untyped-def]
    lines = [
        f"# SAC throughput ({date.today()}, {machine()}, torch {torch.__version__}, 1 thread)",
        "",
        f"`python benchmarks/sac_throughput.py --grid {args.grid} --rounds {args.rounds} "
        f"--steps {args.steps}`; seed-steps per CPU-second, median over rounds; the ratio to "
        "SB3 at the same batch size is the median of per-round ratios [min, max].",
        "",
        "| variant | seed-steps/s | ratio to SB3 |",
        "|---|---:|---:|",
    ]
    for v in vs:
        rs = ratios[v]
        lines.append(f"| {v.name} | {statistics.median(rates[v]):.1f} | "
                     f"{statistics.median(rs):.2f} [{min(rs):.2f}, {max(rs):.2f}] |")  # fmt: skip
    if not bf16:
        lines += ["", "bf16 rows: skipped, this CPU has no native bf16 (AVX512-BF16 or AMX)."]
    g32, g16 = np.median(gemm["fp32"]), np.median(gemm["bf16"])
    lines += ["", f"GEMM ceiling (512x256 @ 256x256, one core): fp32 {g32:.0f} GFLOP/s, "
              f"bf16 {g16:.0f} GFLOP/s" + ("" if bf16 else " (emulated)"), ""]  # fmt: skip
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
