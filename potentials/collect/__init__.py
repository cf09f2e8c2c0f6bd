"""Make the offline datasets locally: ``python -m potentials.collect``.

The behaviour policy sees the **full** state: it is trained on the base task
(``gym.make("Hopper-v5")``, full observation) and the datasets store full
observations, so any mask can be applied later (``potentials.transitions``) and the
masked-out dims are true confounders of the logged actions.

SAC levels (default)::

    python -m potentials.collect --task Hopper-v5     # registry.yaml's recipe (v1)
    python -m potentials.collect --task Hopper-v5 --levels simple,medium,expert \
        --budgets 10000,40000,120000 --steps-per-level 100000

trains one SB3 SAC policy (SB3 defaults; ``buffer_size`` capped at the largest
budget, which changes nothing as the buffer never wraps) and snapshots it at each
level: at the first episode end where the mean of the last 10 training returns
reaches the level's target (``--target-returns``, by default the task's
``datasets:`` entry in registry.yaml), or at fixed budgets (``--budgets``). It records
each level with its snapshot and writes ``confounded/<name>/<level>-v<N>`` under
``$MINARI_DATASETS_PATH`` (``N``: the recipe's version for the whole recipe at its
targets and default recording, else 0, or ``--dataset-version``). Actions are
recorded **stochastically** (the policy's squashed-Gaussian sample,
``predict(deterministic=False)``): the potentials need action variance. Training
is resumable: the work dir ``<out-dir>/<task>/`` (``<task>-v<N>/`` for a later
version) holds the latest model and replay buffer (every ``--checkpoint-every`` steps
and at each budget), ``state.json``,
the level snapshots, ``train_log.csv`` and the recorded episodes; rerunning the
same command after a kill continues from the latest checkpoint, and a larger last
budget or step cap continues it further.

Tiny data in seconds (tests, README demo)::

    python -m potentials.collect --task Hopper-v5 --tiny
    python -m potentials.collect --task Hopper-v5 --tiny --levels tiny-random,tiny-damped

Scripted random policies (uniform actions scaled by 1.0 / 0.1 / 0.02; ``tiny``
mixes the three), 100-step episodes, so the data has terminated and truncated
episodes of clearly different returns.

Other modes: ``--download ID ...`` (fetch official Minari IDs, e.g. the D4RL Adroit
data), ``--report [--doc docs/datasets.md]`` (the table of local datasets).
Adroit tasks are refused: SAC does not learn them from scratch at these budgets.

Modules: ``levels`` (levels, budgets, target returns, refused tasks), ``record``
(episodes of a policy), ``tiny`` (scripted tiny data), ``workdir`` (SAC work dir and
checkpoints), ``train`` (SAC training to budgets or targets, resume, growing a
buffer), ``snapshots`` (recording levels with their snapshots), ``cache``
(recorded-episode cache), ``write`` (Minari datasets), ``report`` (the table), ``cli``
(the command line).
"""

from potentials.collect.behaviour_sac import collect_sac
from potentials.collect.cli import main
from potentials.collect.levels import (
    LEVEL_FRACTIONS,
    TINY_LEVELS,
    CollectRefused,
    check_collectable,
    default_budgets,
)
from potentials.collect.record import random_policy_returns, record_episodes
from potentials.collect.report import DOC_BEGIN, DOC_END, report, update_doc
from potentials.collect.tiny import collect_tiny

__all__ = [
    "CollectRefused",
    "DOC_BEGIN",
    "DOC_END",
    "LEVEL_FRACTIONS",
    "TINY_LEVELS",
    "check_collectable",
    "default_budgets",
    "record_episodes",
    "random_policy_returns",
    "collect_tiny",
    "collect_sac",
    "report",
    "update_doc",
    "main",
]
