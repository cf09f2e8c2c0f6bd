"""How much signal a potential carries along trained agents' own trajectories.

    python benchmarks/shaping_signal.py runs/bench --env ConfoundedHopper-v5-mask2 \
        [--potential causal] [--own] [--episodes 10] [--max-episode-steps N] \
        [--out docs/results/shaping_signal.md]

For every run of ``--env`` under the results tree (``OUT/<env>/<arm>/seed<k>``, and the
``full`` runs under the base task, ``OUT/Hopper-v5/full/seed<k>``) that has a snapshot,
this loads the agent's deterministic policy with the loader of the engine its
``config.json`` names (SB3's ``model.zip``, or the batched engine's safetensors:
``confounded_envs.benchmark.policies.load_policy``), plays ``--episodes`` episodes on
``--env`` shaped with the scoring potential and reports, over the visited states:

- phi's mean, spread and range: a potential that is nearly constant along the agent's
  states adds ``beta * (phi(s') - phi(s)) ~ 0`` per step and can hardly steer it;
- the Spearman correlation of phi(s_t) with the realised discounted return-to-go
  (gamma 0.99, of the true reward): does phi rank states as the agent's future does?
- the per-step shaping term's std against the true reward's std, on the steps that do
  not terminate, and the mean shaping term of the terminating steps: there
  ``phi(s_T) = 0``, so the term is ``-beta * phi(s_{T-1})``, a fall penalty that a
  nearly constant potential still gives.

Which potential scores a run (the table's "scored with" column says, with its beta,
gamma_pbrs and, for ``constant``, c):

- default: ``--potential`` (``causal``; any shaped arm: ``cql``, ``trex``, ``constant``,
  ``causal-invariant``) for every agent, whatever it was trained with;
- ``--own``: each shaped arm with its own shaping as it trained (its env as the
  benchmark builds it, with the run's beta and gamma_pbrs: ``constant`` phi = c, the
  checkpoint's ``phi_mean``; ``causal-invariant`` the causal potential at gamma_pbrs =
  SAC's gamma), and the unshaped arms (``none``, ``full``) with ``--potential``.

A ``full`` agent acts on the base task's full observation, but the potential is one of
the masked observation: it plays the same episodes on ``--env``, acting on the full
observation put back together from the visible dims and ``info["hidden_obs"]``, and its
states are scored by the potential of their masked view (the mask of ``--env``).
``framestack`` agents are not scored (their observations are stacked). A run folder with
no snapshot, no config.json or an unknown engine is reported in one line and skipped.
``--max-episode-steps`` caps the episodes (default: the task's limit; for quick checks).

Episodes are reset with seeds no training or protocol evaluation uses (10**8 + i).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from scipy.stats import spearmanr

from confounded_envs.benchmark.config import ARMS, DISPLAY, RunConfig, order_methods, shaping_of
from confounded_envs.benchmark.envs import base_id_of, make_env, shaping_info
from confounded_envs.benchmark.markdown import md_table
from confounded_envs.benchmark.policies import RunPolicy, load_policy, read_run_config
from confounded_envs.errors import UserError
from confounded_envs.masks import Mask
from confounded_envs.provenance import machine
from confounded_envs.wrappers import MaskObservation

SEED_BASE = 10**8  # far from the protocol's training and evaluation seeds
SHAPED_ARMS = [a for a in ARMS if shaping_of(a) is not None]

Policy = Callable[[np.ndarray], Any]
View = Callable[[np.ndarray, dict[str, Any]], np.ndarray]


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


def rollout(
    policy: Policy, env: gym.Env, episodes: int, gamma: float = 0.99, view: View | None = None
) -> Trace:
    """``episodes`` episodes of ``policy`` on the shaped ``env``; ``view(obs, info)`` is
    what the policy sees (default: the env's observation)."""
    keys = ("phi", "rtg", "reward", "shaping", "terminal")
    cols: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    returns = []
    for i in range(episodes):
        obs, info = env.reset(seed=SEED_BASE + i)
        phi, rew, shp, term, done = [info["potential"]], [], [], [], False
        while not done:
            action = policy(obs if view is None else view(obs, info))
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


def mask_of(env: gym.Env) -> Mask | None:
    """The mask of a confounded env (None for an env that masks nothing)."""
    while isinstance(env, gym.Wrapper):
        if isinstance(env, MaskObservation):
            return env.mask
        env = env.env
    return None


def full_view(mask: Mask) -> View:
    """The base task's observation of a masked step: the visible dims and the hidden ones
    (``info["hidden_obs"]``) back in place, float32 as the ``full`` arm's env gives it."""

    def view(obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        full = np.empty(mask.obs_dim, dtype=np.float32)
        full[mask.visible] = obs
        full[mask.hidden] = info["hidden_obs"]
        return full

    return view


def row(method: str, seed: int, step: int, scored_with: str, tr: Trace) -> list[str]:
    rho = spearmanr(tr.phi, tr.rtg).statistic if np.ptp(tr.phi) > 0 else float("nan")
    return [
        method,
        DISPLAY.get(method, method),
        str(seed),
        f"{step:,}",
        scored_with,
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
    "arm",
    "seed",
    "snapshot step",
    "scored with",
    "mean return",
    "mean length",
    "phi mean +- std",
    "phi range",
    "Spearman(phi, RTG)",
    "std(shaping)/std(reward), non-terminal steps",
    "mean shaping at termination",
]


def run_folders(root: Path, env_id: str) -> list[Path]:
    """The seed folders of ``env_id``'s arms, ``full`` (under the base task) included,
    in the tables' arm order, then by seed."""
    folders = list((root / env_id).glob("*/seed*"))
    base = base_id_of(env_id)
    if base != env_id:
        folders += (root / base / "full").glob("seed*")
    rank = {m: i for i, m in enumerate(order_methods({f.parent.name for f in folders}))}

    def key(f: Path) -> tuple[int, int, str]:
        seed = f.name.removeprefix("seed")
        return rank[f.parent.name], int(seed) if seed.isdigit() else -1, f.name

    return sorted((f for f in folders if f.is_dir()), key=key)


class Scorer:
    """The shaped envs that score the runs, one per potential (built once each)."""

    def __init__(self, env_id: str, potential: str, own: bool, **env_kw: Any):
        self.env_id, self.potential, self.own, self.env_kw = env_id, potential, own, env_kw
        self._envs: dict[tuple[Any, ...], gym.Env] = {}

    def env_for(self, cfg: RunConfig) -> tuple[gym.Env, str]:
        """The env that scores run ``cfg``, and the name of its potential."""
        if self.own and shaping_of(cfg.method) is not None:  # as it trained
            arm, beta, gamma = cfg.method, cfg.beta, cfg.gamma_pbrs
        else:
            arm, beta, gamma = self.potential, None, None
        key = (arm, beta, gamma)
        if key not in self._envs:
            self._envs[key] = make_env(self.env_id, arm, beta=beta, gamma_pbrs=gamma, **self.env_kw)
        return self._envs[key], arm

    def close(self) -> None:
        for env in self._envs.values():
            env.close()


def label(arm: str, env: gym.Env, masked_view: bool) -> str:
    info = shaping_info(env)
    text = f"{arm} (beta {info['beta']:g}, gamma_pbrs {info['gamma_pbrs']:g}"
    if "constant" in info:
        text += f", c {info['constant']:.2f}"
    return text + (") of the masked obs" if masked_view else ")")


def _trained_hash_differs(run: Path, env: gym.Env) -> bool:
    applied = read_run_config(run)[1].get("applied", {})
    trained = applied.get("potential_sha256")
    return bool(trained) and trained != shaping_info(env).get("potential_sha256")


def score_run(run: Path, policy: RunPolicy, scorer: Scorer, episodes: int) -> list[str]:
    """One table row for the run folder ``run``.

    Raises:
        UserError: an arm this tool cannot score, or observation sizes that do not match.
    """
    cfg = policy.config
    if cfg.method == "framestack":
        raise UserError(f"{run}: framestack agents see stacked observations; not scored")
    env, arm = scorer.env_for(cfg)
    mask = mask_of(env)
    view = full_view(mask) if cfg.method == "full" and mask is not None else None
    shape = env.observation_space.shape or (0,)
    want = mask.obs_dim if view is not None and mask is not None else int(np.prod(shape))
    if policy.obs_dim != want:
        raise UserError(
            f"{run}: the policy takes {policy.obs_dim}-dim observations, "
            f"{scorer.env_id} gives {want}"
        )
    if scorer.own and arm == cfg.method and _trained_hash_differs(run, env):
        print(f"warning: {run} trained with another {arm} potential file than the one "
              "scoring it (config.json: applied.potential_sha256)", flush=True)  # fmt: skip
    tr = rollout(policy, env, episodes, view=view)
    return row(cfg.method, cfg.seed, policy.timesteps, label(arm, env, view is not None), tr)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("run_root", type=Path)
    p.add_argument("--env", required=True)
    p.add_argument(
        "--potential", default="causal", choices=SHAPED_ARMS,
        help="the potential that scores every agent (with --own: the unshaped ones)",
    )  # fmt: skip
    p.add_argument(
        "--own", action="store_true",
        help="score each shaped arm with its own shaping as it trained",
    )  # fmt: skip
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--max-episode-steps", type=int, default=None)
    p.add_argument("--checkpoint-dir", default=None)
    p.add_argument("--out", type=Path, default=None, help="write a markdown table here too")
    args = p.parse_args(argv)

    scorer = Scorer(
        args.env, args.potential, args.own,
        checkpoint_dir=args.checkpoint_dir, max_episode_steps=args.max_episode_steps,
    )  # fmt: skip
    rows, skipped = [], []
    try:
        for run in run_folders(args.run_root, args.env):
            try:
                rows.append(score_run(run, load_policy(run), scorer, args.episodes))
            except UserError as err:
                skipped.append(str(err))
                print(f"skipped: {err}", flush=True)
                continue
            print(" | ".join(rows[-1]), flush=True)
    finally:
        scorer.close()
    if not rows:
        raise SystemExit(f"no run with a snapshot under {args.run_root} for {args.env}")

    table = md_table(HEADER, rows)
    if args.out is not None:
        stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
        cmd = (
            f"python benchmarks/shaping_signal.py {args.run_root} --env {args.env} "
            f"--potential {args.potential} --episodes {args.episodes}"
            + (" --own" if args.own else "")
            + (f" --max-episode-steps {args.max_episode_steps}" if args.max_episode_steps else "")
        )
        title = (
            f"Each arm's own potential (unshaped arms: {args.potential})"
            if args.own
            else f"The {args.potential} potential"
        )
        notes = "".join(f"\n- not scored: {s}" for s in skipped)
        args.out.write_text(
            f"# {title} along the agents' trajectories ({args.env})\n\n"
            f"`{cmd}` ({machine()}, {stamp}); {args.episodes} deterministic "
            "episodes per agent. A `full` agent's states are scored by the potential of their "
            f"masked view.\n\n{table}\n" + (f"\n{notes.lstrip()}\n" if notes else "")
        )
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
