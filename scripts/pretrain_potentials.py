"""Fit the packaged potentials and register them in the package's ``registry.yaml``.

    python scripts/pretrain_potentials.py --env ConfoundedHopper-v5-mask2 \\
        --methods causal,cql,trex [--budget small] [--register]

For each (env, method) this runs ``python -m potentials.fit`` on the pooled
``simple``, ``medium`` and ``expert`` datasets of the task (made by
``potentials.collect``, found under ``MINARI_DATASETS_PATH``), writing into
``confounded_envs/pretrained/``; ``--register`` then rewrites the
``checkpoints:`` section of the top-level ``registry.yaml`` with every
checkpoint found there (path relative to the package, sha256 of both files)
and ``docs/checkpoints.md``. Budgets smaller than the paper's are recorded in
each checkpoint's metadata (``hyperparameters``) and in the doc. Resumable:
rerun the same command after a kill.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from confounded_envs.argparsing import positive_int
from confounded_envs.registry import PACKAGE_DIR, package_registry
from potentials import checkpoint_report, fit
from potentials.install_refits import write_package_registry
from potentials.minari_io import dataset_id

ROOT = PACKAGE_DIR.parent
OUT = PACKAGE_DIR / "pretrained"

# Epoch budgets these 2-core machines afford (the paper: causal 50 + 200, CQL ~1M steps).
# NOTE: with ~300k transitions, 40 epochs are ~12k gradient steps, against the paper's
# ~600k (200 epochs of 3M). The value bound converges only as fast as its targets move:
# the paper's tau 0.005 every 3 steps gives ~1000 target time constants over 600k steps,
# but only ~20 over 12k, and a fit with it was still rising linearly after 40 epochs
# (potential >= return-to-go on 60% of states). The small budget therefore moves the
# targets at tau 0.05 every step (~600 time constants in 12k steps); recorded in the
# checkpoint's hyperparameters.
BUDGETS: dict[str, dict[str, list[str]]] = {
    "small": {
        "causal": [
            "--model-epochs",
            "10",
            "--value-epochs",
            "40",
            "--bf16-targets",
            "--tau",
            "0.05",
            "--target-update-every",
            "1",
        ],
        "cql": ["--epochs", "10"],
        "trex": ["--epochs", "20"],
    },
    # What one 3-hour session on 2 cores affords for 15 IDs at once (~10 CPU-min each):
    # the mask2 fit's value bound had reached its plateau by epoch 8 of 40, so 12 epochs
    # keep the bound; CQL gets one pass over the data (~300 gradient steps), a weak
    # baseline: refit with --budget small or paper before relying on it.
    "fast": {
        "causal": [
            "--model-epochs",
            "6",
            "--value-epochs",
            "12",
            "--bf16-targets",
            "--tau",
            "0.05",
            "--target-update-every",
            "1",
        ],
        "cql": ["--epochs", "1"],
        "trex": ["--epochs", "20"],
    },
    "paper": {"causal": [], "cql": [], "trex": []},
    # Issue 21's refits: the paper's causal budget and target moves (50 + up to 200 epochs,
    # tau 0.005 every 3 steps), phase 2 stopping once the mean bound moves < 0.5% over 10
    # epochs; CQL and T-REX at the small budget.
    "refit": {
        "causal": ["--stop-tolerance", "0.005", "--stop-window", "10"],
        "cql": ["--epochs", "10"],
        "trex": ["--epochs", "20"],
    },
}


# Per-task changes, whatever the budget. Ant's 104 visible dims make CQL's actor and twin
# Q nets at width 256 a 1.15 MB checkpoint; width 224 keeps it under the 1 MB that a
# packaged checkpoint may take (recorded in its hyperparameters like any other).
TASK_ARGS = {("Ant-v5", "cql"): ["--hidden", "224"]}


def base_of(env_id: str) -> str:
    import gymnasium as gym

    import confounded_envs  # noqa: F401

    return gym.spec(env_id).kwargs["base_id"]


def datasets_for(env_id: str) -> list[str]:
    """The task's current datasets (registry.yaml's version)."""
    return [dataset_id(base_of(env_id), lv) for lv in ("simple", "medium", "expert")]


def fit_one(
    env_id: str,
    method: str,
    budget: str,
    threads: int,
    out: Path = OUT,
    extra: tuple[str, ...] = (),
) -> None:
    ds = [a for d in datasets_for(env_id) for a in ("--dataset", d)]
    argv = [
        "--env",
        env_id,
        "--method",
        method,
        *ds,
        "--out",
        str(out.relative_to(ROOT) if out.is_relative_to(ROOT) else out),
        "--threads",
        str(threads),
        *BUDGETS[budget][method],
        *TASK_ARGS.get((base_of(env_id), method), []),
        *(extra if method == "causal" else []),
    ]
    print("python -m potentials.fit " + " ".join(argv), flush=True)
    rc = fit.main(argv)
    if rc:  # stop: the registry must not list a checkpoint that was not written
        raise SystemExit(f"potentials.fit failed (exit {rc}) for {env_id} {method}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", action="append", default=[], help="confounded ID (repeat)")
    p.add_argument("--methods", default="causal,cql,trex", help="comma-separated methods")
    p.add_argument("--budget", choices=list(BUDGETS), default="small")
    p.add_argument(
        "--threads", type=positive_int, default=1, help="torch threads per fit (1: see fit --help)"
    )
    p.add_argument("--register", action="store_true", help="update registry.yaml and the doc")
    p.add_argument(
        "--out", type=Path, default=OUT, help="where the checkpoints go (default: the package's)"
    )
    p.add_argument(
        "--propensity",
        choices=["paper", "box"],
        default="paper",
        help="the causal fits' rule for p",
    )
    args = p.parse_args()
    if not args.env and not args.register:  # else it would fit nothing and exit 0
        p.error(
            "name the confounded IDs to fit with --env (repeat it), e.g. --env "
            "ConfoundedHalfCheetah-v5-mask1, or give --register alone to re-register the "
            "checkpoints already there"
        )
    args.out = args.out.expanduser().resolve()
    if args.register and args.out != OUT:
        p.error(f"--register registers the package's checkpoints ({OUT}); drop --out or --register")
    extra = ("--propensity", args.propensity) if args.propensity != "paper" else ()
    os.chdir(ROOT)  # the commands recorded in the metadata use paths relative to the repo
    for env_id in args.env:
        for method in args.methods.split(","):
            fit_one(env_id, method, args.budget, args.threads, args.out, extra)
    if args.register:
        write_package_registry()
        package_registry.cache_clear()
        if checkpoint_report.write_doc():
            raise SystemExit(f"registered, but {checkpoint_report.DOC_COMMAND} failed (above)")


if __name__ == "__main__":
    main()
