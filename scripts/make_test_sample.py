"""A small, committed sample of a task's offline data for the checkpoint tests.

    MINARI_DATASETS_PATH=data/minari python scripts/make_test_sample.py --task Hopper-v5

Writes ``tests/data/<name>_sample.npz`` (``<name>_sample_v<N>.npz`` for the datasets'
version N > 0, so that each checkpoint is judged on a sample of its own data): 5000
seeded rows of the pooled simple, medium and expert datasets, with the full
observation, the raw discounted return-to-go (gamma 0.99), the number of remaining
steps and whether the row's episode ends in a termination (``terminated_end``; samples
made before it was recorded lack it), so a test can normalise the return-to-go with any
checkpoint's reward statistics and compare the potential with it
(``potentials.evaluation_data``). The datasets themselves stay out of git (they are
large).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import confounded_envs
from confounded_envs.argparsing import positive_int
from confounded_envs.errors import UserError, run_cli
from confounded_envs.registry import package_registry
from potentials.minari_io import dataset_id, dataset_version
from potentials.transitions import load_transitions


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="Hopper-v5")
    p.add_argument("--n", type=positive_int, default=5000, help="rows (default 5000)")
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument(
        "--dataset-version", type=int, help="the datasets' version (default: the current one)"
    )
    args = p.parse_args()
    raise SystemExit(run_cli(lambda: write_sample(args), "scripts/make_test_sample.py"))


def write_sample(args: argparse.Namespace) -> None:
    tasks = package_registry().tasks
    if args.task not in tasks:
        raise UserError(f"unknown task {args.task!r}; give one of {', '.join(sorted(tasks))}")
    task = tasks[args.task]
    env_id = confounded_envs.register_confounded(args.task, mask=[0])
    ids = [dataset_id(args.task, lv, args.dataset_version) for lv in ("simple", "medium", "expert")]
    tr = load_transitions(ids, env_id)
    full = np.empty((len(tr), task.obs_dim), dtype=np.float32)
    full[:, list(tr.mask)] = tr.hidden_obs
    full[:, [d for d in range(task.obs_dim) if d not in tr.mask]] = tr.obs
    rtg = tr.returns_to_go(args.gamma)
    ends = np.r_[np.flatnonzero(tr.episode[1:] != tr.episode[:-1]), len(tr) - 1]
    lengths = np.diff(np.r_[-1, ends])
    remaining = np.repeat(ends, lengths) - np.arange(len(tr)) + 1
    terminated_end = np.repeat(tr.terminated[ends].astype(bool), lengths)
    if args.n > len(tr):
        raise UserError(
            f"--n {args.n} is more rows than the {len(tr)} transitions of {', '.join(ids)}; "
            f"give --n {len(tr)} or less"
        )
    rows = np.random.default_rng(0).choice(len(tr), size=args.n, replace=False)
    version = max(dataset_version(i) or 0 for i in ids)  # v0 keeps the name it had
    suffix = f"_v{version}" if version else ""
    out = Path(__file__).resolve().parents[1] / "tests" / "data" / f"{task.name}_sample{suffix}.npz"
    np.savez_compressed(
        out,
        obs=full[rows],
        rtg=rtg[rows],
        remaining=remaining[rows],
        terminated_end=terminated_end[rows],
        dataset_index=tr.dataset_index[rows],
        gamma=args.gamma,
        datasets=np.array(ids),
    )
    print(f"wrote {out} ({out.stat().st_size // 1024} KiB)")


if __name__ == "__main__":
    main()
