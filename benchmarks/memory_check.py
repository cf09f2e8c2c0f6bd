"""The recurrent engine's memory check: a POMDP only a memory solves, recurrent vs feed-forward SAC.

The task, ``CueMemory-v0`` (made for this check): an episode lasts 20 steps; the first
observation shows a cue ``c`` in {-1, +1}, drawn at reset, and every later one hides it
(``(0, t / 20)``). Every step pays ``-(a - c)^2`` for the action ``a`` in [-1, 1]. A
policy that remembers the cue earns 0; the best memoryless one answers the first step
and then plays ``a = 0``, earning -19; a uniform random one about -26.7.

The plan, fixed before the runs:

- arms: ``recurrent`` (the recurrent engine) and ``none`` (feed-forward SAC on the
  batched engine), 3 seeds each (0, 1, 2), 10,000 env steps, the same SAC settings
  (``net_arch`` 64,64, 1,000 warm-up steps, a 10,000 buffer); the recurrent arm samples
  16 segments of 20 steps (one episode), the feed-forward one 320 transitions (as many);
- metric: each seed's mean return over the last 3 evaluations (10 episodes each, every
  1,000 steps);
- pass: every recurrent seed above -19 (what no memoryless policy can beat) **and** the
  recurrent mean above the feed-forward mean, with a one-sided Welch t-test p < 0.05.

Run (resumable: rerun the same command; runs under ``--out``)::

    python benchmarks/memory_check.py            # train both arms, then report
    python benchmarks/memory_check.py --report   # the report from finished runs only

It writes ``docs/results/memory_check.md`` and the runs' ``eval.csv`` files under
``docs/results/runs_memory_check/``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from dataclasses import replace
from datetime import date
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from confounded_envs.provenance import machine

HORIZON = 20
ENV_ID = "CueMemory-v0"
STEPS, SEEDS, LAST_EVALS = 10_000, (0, 1, 2), 3
MEMORYLESS_BEST = -(HORIZON - 1.0)
OUT = Path("~/.cache/confounded-envs/memory_check").expanduser()
RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"


class CueMemory(gym.Env[np.ndarray, np.ndarray]):
    """Remember the cue (see the module doc)."""

    def __init__(self, horizon: int = HORIZON):
        self.horizon = horizon
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.cue, self.t = 1.0, 0

    def _obs(self) -> np.ndarray:
        return np.array([self.cue if self.t == 0 else 0.0, self.t / self.horizon], np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.cue, self.t = float(self.np_random.choice([-1.0, 1.0])), 0
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        reward = -float((float(np.clip(action[0], -1, 1)) - self.cue) ** 2)
        self.t += 1
        return self._obs(), reward, False, False, {}


def register() -> None:
    if ENV_ID not in gym.registry:
        gym.register(ENV_ID, entry_point=CueMemory, max_episode_steps=HORIZON)


def configs(out: Path) -> list:
    from confounded_envs.benchmark.config import RunConfig, SACConfig

    sac = SACConfig(net_arch=[64, 64], learning_starts=1_000, buffer_size=10_000,
                    batch_size=HORIZON * 16, seq_len=HORIZON, seq_batch=16)  # fmt: skip
    common = dict(total_steps=STEPS, eval_every=1_000, eval_episodes=10,
                  snapshot_every=2_000, out=str(out))  # fmt: skip
    return [
        RunConfig(ENV_ID, method, seed, sac=replace(sac), engine=engine, **common)  # type: ignore[arg-type]
        for method, engine in (("recurrent", "recurrent"), ("none", "batched"))
        for seed in SEEDS
    ]


def train(out: Path) -> None:
    from confounded_envs.benchmark.engines import run_unit

    cfgs = configs(out)
    for method in ("recurrent", "none"):
        unit = [c for c in cfgs if c.method == method]
        for r in run_unit(unit, progress="bar"):
            print(f"{r.status} {r.env}/{r.method}/seed{r.seed}: {r.timesteps} steps", flush=True)


def _score(run: Path) -> float:
    import csv

    with (run / "eval.csv").open() as f:
        rows = list(csv.DictReader(f))
    if not rows or int(rows[-1]["timesteps"]) < STEPS:
        raise SystemExit(f"{run}: not finished (rerun without --report)")
    return float(np.mean([float(r["mean_return"]) for r in rows[-LAST_EVALS:]]))


def report(out: Path) -> str:
    from scipy import stats

    rec, ff = (np.array([_score(out / ENV_ID / m / f"seed{s}") for s in SEEDS])
               for m in ("recurrent", "none"))  # fmt: skip
    test = stats.ttest_ind(rec, ff, equal_var=False, alternative="greater")
    above = bool((rec > MEMORYLESS_BEST).all())
    better = bool(rec.mean() > ff.mean() and test.pvalue < 0.05)
    rows = "\n".join(f"| {s} | {r:.2f} | {f:.2f} |" for s, r, f in zip(SEEDS, rec, ff, strict=True))
    return f"""# Memory check: recurrent SAC against feed-forward SAC on CueMemory-v0

Command: `python benchmarks/memory_check.py` (plan and task in its docstring, fixed before
the runs), {date.today()}, {machine()}, torch {torch.__version__}, one thread.
{STEPS:,} env steps, seeds {", ".join(map(str, SEEDS))}; score: the mean return of the last
{LAST_EVALS} evaluations (10 episodes each). A memory earns 0, the best memoryless
policy {MEMORYLESS_BEST:.0f}, a uniform random one about -26.7.

| seed | recurrent | feed-forward (`none`, batched) |
|---|---|---|
{rows}
| mean +- sd | {rec.mean():.2f} +- {rec.std(ddof=1):.2f} | {ff.mean():.2f} +- {ff.std(ddof=1):.2f} |

Difference of means {rec.mean() - ff.mean():.2f}; one-sided Welch t-test (recurrent >
feed-forward): t = {test.statistic:.2f}, p = {test.pvalue:.4f}.

**{"PASS" if above and better else "FAIL"}**: every recurrent seed above
{MEMORYLESS_BEST:.0f} ({"yes" if above else "no"}) and the recurrent mean above the
feed-forward mean with p < 0.05 ({"yes" if better else "no"}).

The runs' `eval.csv` files are in `docs/results/runs_memory_check/`.
"""


def copy_logs(out: Path) -> None:
    for m in ("recurrent", "none"):
        for s in SEEDS:
            dest = RESULTS / "runs_memory_check" / m / f"seed{s}"
            dest.mkdir(parents=True, exist_ok=True)
            for name in ("eval.csv", "train.csv", "config.json"):
                shutil.copy(out / ENV_ID / m / f"seed{s}" / name, dest / name)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=OUT, help="where the runs live")
    p.add_argument("--report", action="store_true", help="only the report, from finished runs")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    register()
    if not args.report:
        train(args.out)
    text = report(args.out)
    (RESULTS / "memory_check.md").write_text(text)
    copy_logs(args.out)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
