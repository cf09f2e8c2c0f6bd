"""The command line: ``python -m potentials.collect``."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from confounded_envs.argparsing import (
    DefaultsHelpFormatter,
    OneLineErrorParser,
    add_threads_flag,
    nonnegative_int,
    positive_int,
)
from confounded_envs.errors import UserError, run_cli
from confounded_envs.registry import package_registry
from potentials.collect.behaviour_sac import DEFAULT_STEPS_PER_LEVEL, collect_sac
from potentials.collect.levels import TINY_LEVELS, check_collectable
from potentials.collect.progress import log
from potentials.collect.report import report, update_doc
from potentials.collect.tiny import collect_tiny
from potentials.collect.workdir import default_out_dir
from potentials.minari_io import fetch_dataset

__all__ = ["PROG", "main", "parser"]

PROG = "python -m potentials.collect"


def _budgets(text: str) -> list[int]:
    """Comma-separated integers > 0, e.g. 10000,40000,120000."""
    try:
        return [positive_int(x) for x in text.split(",") if x]
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"must be comma-separated integers > 0, got {text!r}"
        ) from None


def _returns(text: str) -> list[float]:
    """Comma-separated finite numbers, e.g. 150,450,1300 (a return may be negative)."""
    try:
        values = [float(x) for x in text.split(",") if x]
    except ValueError:
        values = []
    if not values or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"must be comma-separated numbers, got {text!r}")
    return values


def _add_sac_flags(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("SAC levels")
    g.add_argument(
        "--steps",
        type=positive_int,
        help="largest SAC budget without --budgets (default 120000); with target returns, "
        "the most steps (default: the registry's)",
    )
    how = g.add_mutually_exclusive_group()
    how.add_argument(
        "--budgets",
        type=_budgets,
        help="SAC steps per level, increasing, e.g. 10000,40000,120000 "
        "(default: 1/12, 1/3 and 1 of --steps)",
    )
    how.add_argument(
        "--target-returns",
        type=_returns,
        metavar="RETURNS",
        help="a return per level, increasing, e.g. 150,450,1300: each level is the "
        "snapshot at the first episode end where the mean of the last 10 training "
        "returns reaches it (default, for simple/medium/expert levels of a task with a "
        "'datasets:' entry in registry.yaml: that entry's targets)",
    )
    g.add_argument(
        "--dataset-version",
        type=nonnegative_int,
        help="write confounded/<name>/<level>-v<N> (default: the registry recipe's version "
        "for its levels at its targets, else 0)",
    )
    g.add_argument(
        "--out-dir",
        type=Path,
        default=default_out_dir(),
        help="work dir root: <out-dir>/<task>/, <task>-v<N>/ for a later dataset version "
        "(resumable SAC state)",
    )
    g.add_argument(
        "--checkpoint-every",
        type=positive_int,
        default=10_000,
        help="SAC steps between checkpoints",
    )
    add_threads_flag(g)
    g.add_argument(
        "--learning-starts", type=nonnegative_int, help="SAC learning_starts (SB3's default 100)"
    )
    g.add_argument("--stop-after-steps", type=positive_int, help=argparse.SUPPRESS)
    g.add_argument("--no-progress", action="store_true", help="no tqdm bar")


def _add_recording_flags(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--steps-per-level",
        type=positive_int,
        help="record whole episodes until this many steps per level "
        "(default: 100000; --tiny: 3000)",
    )
    g.add_argument(
        "--episodes-per-level", type=positive_int, help="record this many episodes per level"
    )
    p.add_argument("--seed", type=nonnegative_int, default=0, help="seed of training and recording")
    p.add_argument(
        "--max-episode-steps",
        type=positive_int,
        help="episode time limit (default: the task's; --tiny: 100)",
    )
    p.add_argument(
        "--ref-episodes",
        type=positive_int,
        help="random-policy episodes for ref_min_score (default: 100; --tiny: 20)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace existing datasets")


def parser() -> argparse.ArgumentParser:
    p = OneLineErrorParser(
        prog=PROG,
        description="Make offline datasets (Minari format, full observations) locally.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("--task", help="base Gymnasium task, e.g. Hopper-v5 (required to collect)")
    p.add_argument(
        "--levels",
        help="comma-separated levels (default: simple,medium,expert; with --tiny: tiny; "
        f"tiny levels: {','.join(TINY_LEVELS)})",
    )
    p.add_argument(
        "--policy",
        choices=["sac", "random"],
        default="sac",
        help="behaviour policy: SAC, or the scripted random policies of --tiny",
    )
    p.add_argument(
        "--tiny",
        action="store_true",
        help="tiny data in seconds: --policy random, 3000 steps, 100-step episodes",
    )
    _add_recording_flags(p)
    _add_sac_flags(p)
    g = p.add_argument_group("other modes")
    g.add_argument(
        "--download",
        nargs="+",
        metavar="ID",
        help="fetch these official Minari datasets from Minari's remote",
    )
    g.add_argument("--report", action="store_true", help="print the table of local datasets")
    g.add_argument("--doc", help="with --report: write the table into this markdown file")
    return p


def recipe_settings(
    base_id: str,
    levels: Sequence[str],
    budgets: Sequence[int] | None,
    target_returns: Sequence[float] | None,
    steps: int | None,
) -> dict[str, Any]:
    """``collect_sac``'s budgets, targets and steps: as given, or registry.yaml's recipe.

    With neither budgets nor targets given, levels that the task's ``datasets:`` entry
    names get that entry's targets and step cap, so ``--task T`` alone makes the
    task's current datasets; otherwise the budgets default to fractions of ``steps``.
    """
    task = package_registry().task(base_id)
    recipe = task.datasets if task else None
    given = budgets is not None or target_returns is not None
    if recipe and not given and set(levels) <= set(recipe.target_returns):
        return {
            "budgets": None,
            "target_returns": [recipe.target_returns[lv] for lv in levels],
            "steps": steps or recipe.steps,
        }
    return {"budgets": budgets, "target_returns": target_returns, "steps": steps or 120_000}


def _collect(args: argparse.Namespace) -> list[str]:
    check_collectable(args.task)
    tiny = args.tiny or args.policy == "random"
    default_levels = "tiny" if tiny else "simple,medium,expert"
    levels = [lv for lv in (args.levels or default_levels).split(",") if lv]
    if tiny:
        return collect_tiny(
            args.task,
            levels,
            steps_per_level=args.steps_per_level or 3000,
            episodes_per_level=args.episodes_per_level,
            max_episode_steps=args.max_episode_steps or 100,
            seed=args.seed,
            ref_episodes=args.ref_episodes or 20,
            overwrite=args.overwrite,
        )
    return collect_sac(
        args.task,
        levels,
        **recipe_settings(args.task, levels, args.budgets, args.target_returns, args.steps),
        dataset_version=args.dataset_version,
        steps_per_level=args.steps_per_level or DEFAULT_STEPS_PER_LEVEL,
        episodes_per_level=args.episodes_per_level,
        seed=args.seed,
        out_dir=args.out_dir,
        checkpoint_every=args.checkpoint_every,
        threads=args.threads,
        learning_starts=args.learning_starts,
        max_episode_steps=args.max_episode_steps,
        ref_episodes=args.ref_episodes or 100,
        overwrite=args.overwrite,
        stop_after_steps=args.stop_after_steps,
        progress=not args.no_progress,
    )["datasets"]


def _run(args: argparse.Namespace) -> int:
    if args.report:
        print(update_doc(args.doc) if args.doc else report())
        return 0
    if args.download:
        for ds_id in args.download:
            ds = fetch_dataset(ds_id, download=True)
            log(f"{ds_id}: {ds.total_episodes} episodes, {ds.total_steps} steps")
        return 0
    if not args.task:
        raise UserError("--task is required (or --report / --download)")
    for ds_id in _collect(args):
        print(ds_id)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; a user mistake is one ``error:`` line and exit code 2."""
    args = parser().parse_args(argv)
    return run_cli(lambda: _run(args), PROG)


if __name__ == "__main__":
    sys.exit(main())
