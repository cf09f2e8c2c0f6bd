"""How much signal a potential carries along trained agents' own trajectories.

    python benchmarks/shaping_signal.py runs/bench --env ConfoundedHopper-v5-mask2 \
        [--potential causal] [--episodes 10] [--out docs/results/shaping_signal.md]

For every run of ``--env`` under the results tree that has a snapshot, this loads the
agent, plays ``--episodes`` deterministic episodes on the env shaped with
``--potential`` (whatever the agent was trained with, so agents of every method are
scored by the same potential) and reports, over the visited states:

- phi's mean, spread and range: a potential that is nearly constant along the agent's
  states adds ``beta * (phi(s') - phi(s)) ~ 0`` per step and can hardly steer it;
- the Spearman correlation of phi(s_t) with the realised discounted return-to-go
  (gamma 0.99, of the true reward): does phi rank states as the agent's future does?
- the per-step shaping term's std against the true reward's std, on the steps that do
  not terminate, and the mean shaping term of the terminating steps: there
  ``phi(s_T) = 0``, so the term is ``-beta * phi(s_{T-1})``, a fall penalty that a
  nearly constant potential still gives.

Episodes are reset with seeds no training or protocol evaluation uses (10**8 + i).
"""

from __future__ import annotations

import argparse
import platform
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from confounded_envs.benchmark.envs import make_env
from confounded_envs.benchmark.markdown import md_table
from confounded_envs.benchmark.sac import SplitLRSAC
from confounded_envs.benchmark.snapshots import find_snapshot

SEED_BASE = 10**8  # far from the protocol's training and evaluation seeds


@dataclass
class Trace:
    """Per-step arrays of one or more episodes, concatenated."""

    phi: np.ndarray  # potential of s_t (the state the action was taken in)
    rtg: np.ndarray  # discounted true return-to-go from s_t
    reward: np.ndarray  # true reward of step t
    shaping: np.ndarray  # shaping term of step t
    terminal: np.ndarray  # step t terminated the episode
    returns: np.ndarray  # undiscounted true return per episode


def _discounted_rtg(rewards: np.ndarray, gamma: float) -> np.ndarray:
    out, acc = np.empty_like(rewards), 0.0
    for t in range(len(rewards) - 1, -1, -1):
        acc = rewards[t] + gamma * acc
        out[t] = acc
    return out


def rollout(model: SplitLRSAC, env, episodes: int, gamma: float = 0.99) -> Trace:
    keys = ("phi", "rtg", "reward", "shaping", "terminal")
    cols: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    returns = []
    for i in range(episodes):
        obs, info = env.reset(seed=SEED_BASE + i)
        phi, rew, shp, term, done = [info["potential"]], [], [], [], False
        while not done:
            action = model.predict(obs, deterministic=True)[0]
            obs, _, terminated, truncated, info = env.step(action)
            rew.append(info["original_reward"])
            shp.append(info["shaping_reward"])
            phi.append(info["potential"])
            term.append(terminated)
            done = terminated or truncated
        r = np.asarray(rew, dtype=np.float64)
        cols["phi"].append(np.asarray(phi[:-1]))  # drop s_T: no action is taken there
        cols["rtg"].append(_discounted_rtg(r, gamma))
        cols["reward"].append(r)
        cols["shaping"].append(np.asarray(shp))
        cols["terminal"].append(np.asarray(term, dtype=bool))
        returns.append(r.sum())
    return Trace(**{k: np.concatenate(v) for k, v in cols.items()}, returns=np.asarray(returns))


def row(method: str, seed: int, step: int, tr: Trace) -> list[str]:
    rho = spearmanr(tr.phi, tr.rtg).statistic if np.ptp(tr.phi) > 0 else float("nan")
    return [
        method,
        str(seed),
        f"{step:,}",
        f"{tr.returns.mean():.0f}",
        f"{len(tr.phi) / len(tr.returns):.0f}",
        f"{tr.phi.mean():.1f} +- {tr.phi.std():.1f}",
        f"{tr.phi.min():.1f} .. {tr.phi.max():.1f}",
        f"{rho:.2f}",
        f"{tr.shaping[~tr.terminal].std() / tr.reward.std():.3f}",
        f"{tr.shaping[tr.terminal].mean():.1f}" if tr.terminal.any() else "none terminated",
    ]


HEADER = [
    "trained with",
    "seed",
    "snapshot step",
    "mean return",
    "mean length",
    "phi mean +- std",
    "phi range",
    "Spearman(phi, RTG)",
    "std(shaping)/std(reward), non-terminal steps",
    "mean shaping at termination",
]


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("run_root", type=Path)
    p.add_argument("--env", required=True)
    p.add_argument("--potential", default="causal", help="causal, cql or trex")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--checkpoint-dir", default=None)
    p.add_argument("--out", type=Path, default=None, help="write a markdown table here too")
    args = p.parse_args(argv)

    env = make_env(args.env, args.potential, checkpoint_dir=args.checkpoint_dir)
    rows = []
    for run in sorted((args.run_root / args.env).glob("*/seed*")):
        snap = find_snapshot(run)
        if snap is None:
            continue
        model = SplitLRSAC.load(snap / "model.zip", device="cpu")
        tr = rollout(model, env, args.episodes)
        seed = int(run.name.removeprefix("seed"))
        rows.append(row(run.parent.name, seed, model.num_timesteps, tr))
        print(" | ".join(rows[-1]), flush=True)
    if not rows:
        raise SystemExit(f"no run with a snapshot under {args.run_root / args.env}")

    table = md_table(HEADER, rows)
    if args.out is not None:
        stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
        cmd = (
            f"python benchmarks/shaping_signal.py {args.run_root} --env {args.env} "
            f"--potential {args.potential} --episodes {args.episodes}"
        )
        args.out.write_text(
            f"# The {args.potential} potential along the agents' trajectories ({args.env})\n\n"
            f"`{cmd}` ({platform.machine()} CPU, {stamp}); {args.episodes} deterministic "
            "episodes per agent.\n\n" + table + "\n"
        )
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
