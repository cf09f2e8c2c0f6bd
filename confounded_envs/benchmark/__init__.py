"""The benchmark protocol: train SAC per (env, method, seed), evaluate, summarise.

Commands::

    python -m confounded_envs.benchmark run --env ConfoundedHopper-v5-mask2 \\
        --shaping none,causal,cql,trex,full,framestack --seeds 5 --steps 1000000 --out runs/bench
    python -m confounded_envs.benchmark summarize runs/bench

Bring your own algorithm: evaluate it with the protocol and write the same
``eval.csv``, and ``summarize`` puts it in the tables::

    from confounded_envs.benchmark import ResultWriter, evaluate_policy, make_eval_env

This package needs the ``benchmark`` extra (SB3, pandas, rliable, matplotlib) for
training and summaries; the evaluation API above needs only gymnasium and numpy,
and SB3/torch/pandas are imported only when their parts are used.
"""

from __future__ import annotations

import warnings
from importlib import import_module
from typing import Any

from confounded_envs.benchmark.config import ARMS, BASELINE, RunConfig, SACConfig, SummaryOptions
from confounded_envs.benchmark.envs import base_id_of, env_key, make_eval_env, make_train_env
from confounded_envs.benchmark.evaluation import eval_index_of, eval_seeds, evaluate_policy
from confounded_envs.benchmark.results import ResultWriter, read_done, run_dir

# Heavy parts (SB3 + torch, pandas), loaded on first use.
_LAZY = {
    "run_job": "engines",
    "run_unit": "engines",
    "JobResult": "runner",
    "SplitLRSAC": "split_lr_sac",
    "make_sac": "split_lr_sac",
    "run_jobs": "executors",
    "LocalExecutor": "executors",
    "RayExecutor": "executors",
    "plan_jobs": "plan",
    "summarize": "summarize",
}

__all__ = [
    "ARMS",
    "BASELINE",
    "RunConfig",
    "SACConfig",
    "SummaryOptions",
    "ResultWriter",
    "base_id_of",
    "env_key",
    "eval_index_of",
    "eval_seeds",
    "evaluate_policy",
    "make_eval_env",
    "make_train_env",
    "read_done",
    "run_dir",
    *_LAZY,
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(f"confounded_envs.benchmark.{_LAZY[name]}"), name)
    if name == "METHODS":  # renamed: it never meant what confounded_envs.METHODS meant
        warnings.warn(
            "confounded_envs.benchmark.METHODS is deprecated; use ARMS", DeprecationWarning, 2
        )
        return ARMS
    raise AttributeError(f"module 'confounded_envs.benchmark' has no attribute {name!r}")
