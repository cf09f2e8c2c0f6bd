"""Reference scores of the base tasks, written into ``registry.yaml``'s ``ref_scores:``.

    python benchmarks/reference_scores.py random [--tasks Hopper-v5,...] [--episodes 100]
    python benchmarks/reference_scores.py sac RUN_ROOT --task Hopper-v5 [--steps 300000]
    ... add --write to put them into confounded_envs/registry.yaml (else they are printed)

``random``: a uniform random policy, ``--episodes`` episodes reset with seeds 0, 1, ...
and actions from the action space seeded with 0; the mean true return.
``sac``: full-state SAC (the benchmark's ``full`` arm) from a results tree: the mean over
its finished seeds of the final-window return (the evidence plan's primary metric) at
``--steps``. ``summarize`` turns the pair into D4RL-style scores,
``100 (R - random) / (sac - random)``.

Every entry records its command, its budget and the date, so the numbers say how they
were made. The registry is edited in place: only the task's ``ref_scores:`` block is
replaced, its comments and everything else are kept.
"""

from __future__ import annotations

import argparse
import re
import sys
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from confounded_envs.registration import make_base
from confounded_envs.registry import PACKAGE_DIR, REF_POLICIES, package_registry

REGISTRY = PACKAGE_DIR / "registry.yaml"
PROG = "python benchmarks/reference_scores.py"


def random_return(base_id: str, episodes: int) -> float:
    """Mean true return of a uniform random policy over ``episodes`` seeded episodes."""
    env = make_base(base_id)  # as the full arm sees it (Adroit: D4RL's reward)
    env.action_space.seed(0)
    total = []
    for i in range(episodes):
        env.reset(seed=i)
        ret, done = 0.0, False
        while not done:
            _, r, term, trunc, _ = env.step(env.action_space.sample())
            ret += float(r)
            done = term or trunc
        total.append(ret)
    env.close()
    return float(np.mean(total))


def sac_return(root: Path, base_id: str, steps: int) -> tuple[float, int]:
    """Mean final-window return at ``steps`` of the finished ``full`` runs; the seed count."""
    from confounded_envs.benchmark.results import EVAL_FILE, read_done, read_result_csv
    from confounded_envs.benchmark.stats import final_window

    finals = []
    for run in sorted((root / base_id / "full").glob("seed*")):
        done = read_done(run)
        if done is None or done["timesteps"] < steps:
            continue
        ev = read_result_csv(run / EVAL_FILE)  # the validated reader summarize uses
        kept = ev.column("timesteps") <= steps
        finals.append(final_window(ev.column("mean_return")[kept]))
    if not finals:
        raise SystemExit(f"no finished full-state run of {base_id} at {steps} steps under {root}")
    return float(np.mean(finals)), len(finals)


def entry_yaml(policy: str, score: float, command: str, budget: str, date: str) -> list[str]:
    """The lines of one ``ref_scores`` entry, indented for a task block."""
    return [
        f"      {policy}:",
        f"        score: {score:.4f}",
        f"        budget: {budget}",
        f'        command: "{command}"',
        f'        date: "{date}"',
    ]


def _block_end(lines: list[str], start: int, indent: int) -> int:
    """The index after the block that starts at ``start`` (lines more indented than it)."""
    i = start + 1
    while i < len(lines) and (not lines[i].strip() or _indent(lines[i]) > indent):
        i += 1
    return i


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip(" "))


def set_ref_score(text: str, base_id: str, policy: str, entry: list[str]) -> str:
    """``text`` (a registry.yaml) with ``tasks.<base_id>.ref_scores.<policy>`` set to
    ``entry``, keeping every other line (and comment) as it was."""
    lines = text.splitlines()
    tasks = next(i for i, ln in enumerate(lines) if ln.rstrip() == "tasks:")
    task = next(
        i
        for i in range(tasks + 1, _block_end(lines, tasks, 0))
        if re.fullmatch(rf"  {re.escape(base_id)}:\s*", lines[i])
    )
    end = _block_end(lines, task, 2)
    refs = next((i for i in range(task + 1, end) if lines[i].rstrip() == "    ref_scores:"), None)
    if refs is None:  # a new block at the end of the task (before trailing blank lines)
        at = end
        while lines[at - 1].strip() == "":
            at -= 1
        lines[at:at] = ["    ref_scores:", *entry]
        return "\n".join(lines) + "\n"
    refs_end = _block_end(lines, refs, 4)
    old = next(
        (i for i in range(refs + 1, refs_end) if lines[i].rstrip() == f"      {policy}:"), None
    )
    if old is None:
        lines[refs_end:refs_end] = entry
    else:
        lines[old : _block_end(lines, old, 6)] = entry
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="policy", required=True)
    r = sub.add_parser("random", help="a uniform random policy")
    r.add_argument("--tasks", default="all", help="comma-separated base tasks, or all")
    r.add_argument("--episodes", type=int, default=100)
    s = sub.add_parser("sac", help="full-state SAC from a results tree")
    s.add_argument("root", type=Path)
    s.add_argument("--task", required=True)
    s.add_argument("--steps", type=int, default=300_000)
    for q in (r, s):
        q.add_argument("--write", action="store_true", help=f"edit {REGISTRY}")
    args = p.parse_args(argv)
    assert args.policy in REF_POLICIES
    date = datetime.now(timezone.utc).strftime("%Y-%m-%d")
    text = REGISTRY.read_text()
    if args.policy == "random":
        tasks = list(package_registry().tasks) if args.tasks == "all" else args.tasks.split(",")
        for base in tasks:
            score = random_return(base, args.episodes)
            cmd = f"{PROG} random --tasks {base} --episodes {args.episodes}"
            entry = entry_yaml("random", score, cmd, f"{args.episodes} episodes", date)
            text = set_ref_score(text, base, "random", entry)
            print(f"{base}: random {score:.2f} over {args.episodes} episodes", flush=True)
    else:
        score, n = sac_return(args.root, args.task, args.steps)
        cmd = f"{PROG} sac {args.root} --task {args.task} --steps {args.steps}"
        entry = entry_yaml("sac", score, cmd, f"{args.steps} steps, {n} seeds, final window", date)
        text = set_ref_score(text, args.task, "sac", entry)
        print(f"{args.task}: full-state SAC {score:.2f} ({n} seeds at {args.steps} steps)")
    if args.write:
        REGISTRY.write_text(text)
        package_registry.cache_clear()
        package_registry()  # the edited file still parses
        print(f"wrote {REGISTRY}")


if __name__ == "__main__":
    sys.exit(main())
