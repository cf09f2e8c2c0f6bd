"""The paper's tables from a results tree: load every ``eval.csv``, score, write.

The parts, one idea each: :mod:`~confounded_envs.benchmark.stats` (per-seed scores,
per-env means, aggregates and CIs), :mod:`~confounded_envs.benchmark.refscores`
(baseline- and D4RL-normalised scores), :mod:`~confounded_envs.benchmark.markdown`
(the tables) and :mod:`~confounded_envs.benchmark.plots`. Their public names are
importable from here too.

Scores, in short: per seed the best (max of a rolling mean over ``window``
evaluations), final, steps-to-best, AUC and final-window mean; per (env, method)
mean +- sample std (``ddof=1``) over seeds and the paper's best (max of the seed-mean
curve); between arms (:mod:`~confounded_envs.benchmark.compare`) the difference with
its bootstrap CI, Welch's t, the permutation p and the probability of improvement;
across envs, per method, mean / median / IQM of ``score / mean baseline score`` of
the env with stratified-bootstrap CIs from rliable, and with reference scores the
D4RL-style score ``100 * (R - ref_min) / (ref_max - ref_min)``. ``full`` runs live
under the base task and are shown in the row of every confounded env of that task.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import pandas as pd

from confounded_envs.benchmark.compare import compare_arms
from confounded_envs.benchmark.config import DISPLAY, METHOD_ORDER, SummaryOptions, order_methods
from confounded_envs.benchmark.markdown import budget_markdown, to_markdown
from confounded_envs.benchmark.prereg import Plan, load_plan
from confounded_envs.benchmark.refscores import (
    REGISTRY_SOURCE,
    load_ref_scores,
    normalise,
    ref_scores_from_minari,
    registry_ref_scores,
)
from confounded_envs.benchmark.results import EVAL_FILE, read_result_csv
from confounded_envs.benchmark.stats import (
    METRICS,
    RLIABLE_MISSING,
    aggregate,
    budget_trend,
    curve_best,
    env_table,
    place_full_runs,
    seed_stats,
)
from confounded_envs.errors import UserError

__all__ = [
    "SummaryOptions",
    "Summary",
    "load_evals",
    "seed_stats",
    "env_table",
    "normalise",
    "aggregate",
    "load_ref_scores",
    "ref_scores_from_minari",
    "registry_ref_scores",
    "REGISTRY_SOURCE",
    "summarize",
    # moved to config, stats and markdown; importable from here as before
    "DISPLAY",
    "METHOD_ORDER",
    "METRICS",
    "RLIABLE_MISSING",
    "budget_trend",
    "order_methods",
    "place_full_runs",
    "to_markdown",
]


# The per-seed columns averaged per (env, method), in the per_env table's order.
_SCORE_COLUMNS = (
    "best",
    "final",
    "steps_to_best",
    "auc",
    "final_window",
    "d4rl_best",
    "d4rl_final",
)


@dataclass
class Summary:
    """The tables ``summarize`` writes, as DataFrames, and the markdown it prints."""

    per_seed: pd.DataFrame
    per_env: pd.DataFrame
    aggregates: pd.DataFrame
    evals: pd.DataFrame
    markdown: str
    files: list[Path] = field(default_factory=list)
    comparisons: pd.DataFrame = field(default_factory=pd.DataFrame)
    plan: Any = None  # the PlanResult of --plan (confounded_envs.benchmark.verdict)


def _load_one(path: Path) -> pd.DataFrame:
    """One validated ``eval.csv`` as env, method, seed, timesteps, mean_return."""
    table = read_result_csv(path)
    if table.header and "mean_return" not in table.header:
        raise UserError(f"{path}, line 1: the header {table.header} has no 'mean_return' column")
    if not len(table.values):
        return pd.DataFrame()
    df = pd.DataFrame(
        {
            "timesteps": table.column("timesteps").astype(int),
            "mean_return": table.column("mean_return"),
        }
    )
    seed_dir, method_dir = path.parent, path.parent.parent
    df.insert(0, "seed", int(seed_dir.name.removeprefix("seed")))
    df.insert(0, "method", method_dir.name)
    df.insert(0, "env", method_dir.parent.name)
    return df


def load_evals(run_dirs: str | Path | Sequence[str | Path]) -> pd.DataFrame:
    """Every ``<env>/<method>/seed<k>/eval.csv`` below the run dirs, in one long table.

    Columns: env, method, seed, timesteps, mean_return.

    Raises:
        UserError: a run dir is missing or holds no ``eval.csv``, or a row of one is
            damaged (the message names the file and line).
    """
    roots = [run_dirs] if isinstance(run_dirs, (str, Path)) else list(run_dirs)
    frames = []
    seen: dict[tuple[str, ...], Path] = {}
    for root in roots:
        if not Path(root).is_dir():
            raise UserError(f"{root}: no such results directory")
        for path in sorted(Path(root).glob(f"*/*/seed*/{EVAL_FILE}")):
            if not path.parent.name.removeprefix("seed").isdigit():
                continue  # not a run directory of ours (seed<k>)
            run = path.parent.relative_to(root).parts
            if run in seen:  # two copies would be read as one run of twice the evaluations
                raise UserError(
                    f"{seen[run]} and {path} are the same run ({'/'.join(run)}) in two results "
                    "trees; pass only one of them"
                )
            seen[run] = path
            df = _load_one(path)
            if not df.empty:
                frames.append(df)
    if not frames:
        where = ", ".join(map(str, roots))
        raise UserError(f"no <env>/<method>/seed<k>/{EVAL_FILE} with evaluations below {where}")
    return pd.concat(frames, ignore_index=True)


def _apply_plan(
    plan: str | Path | Plan, evals: pd.DataFrame, opts: SummaryOptions, roots: list[Path]
) -> Any:
    """The plan's result and options cut at its budget (unless --max-steps says otherwise)."""
    from confounded_envs.benchmark.protocol import protocol_problems
    from confounded_envs.benchmark.verdict import apply_plan

    plan = plan if isinstance(plan, Plan) else load_plan(plan)
    problems = protocol_problems(plan, roots)
    if problems:
        raise UserError(
            f"{plan.path}: the runs were not all made with one protocol: {'; '.join(problems)}. "
            "Rerun the odd ones with the plan's command, or pass only the tree that holds it"
        )
    result = apply_plan(plan, evals, opts)
    if opts.max_steps is None:
        opts = replace(opts, max_steps=plan.budget_steps)
    return result, opts


def _drop_short_runs(evals: pd.DataFrame, budget: int) -> tuple[pd.DataFrame, str]:
    """The evaluations of the runs that reach ``budget``, and a note naming the others
    (a run still going would enter the tables with its final window read early)."""
    last = evals.groupby(["env", "method", "seed"])["timesteps"].max()
    short = last[last < budget]
    if short.empty:
        return evals, ""
    keep = ~evals.set_index(["env", "method", "seed"]).index.isin(short.index)
    runs = "; ".join(f"{m} seed {s} ({t:,})" for (_, m, s), t in short.items())
    note = (
        f"Left out of the tables below: {len(short)} run(s) short of the plan's budget of "
        f"{budget:,} steps (last evaluation in brackets): {runs}.\n\n"
    )
    return evals[keep].reset_index(drop=True), note


def _exploratory(md: str) -> str:
    """Label every section of the tables as exploratory (the plan's come first)."""
    body = md.replace("\n## ", "\n## Exploratory: ")
    body = "## Exploratory: " + body.removeprefix("## ") if body.startswith("## ") else body
    return (
        "# Exploratory (not pre-registered)\n\nEverything below is exploratory: comparisons "
        "and metrics the plan does not name, and the plan's own at other looks.\n\n" + body
    )


def summarize(
    run_dirs: str | Path | Sequence[str | Path],
    out: str | Path | None = None,
    opts: SummaryOptions | None = None,
    plots: bool = True,
    plan: str | Path | Plan | None = None,
) -> Summary:
    """Compute every table, write them (markdown + CSV, and PNG plots) to ``out``.

    ``out`` defaults to the first run dir. With a ``plan`` (a plan file or a loaded
    :class:`~confounded_envs.benchmark.prereg.Plan`) the pre-registered analysis comes
    first and everything else is labelled exploratory; the tables are cut at the plan's
    budget unless ``opts.max_steps`` is set.

    Raises:
        UserError: a damaged or missing results tree; a plan file with a mistake (its
            line), or runs that do not match the plan (what is missing).
    """
    opts = opts or SummaryOptions()
    roots = [run_dirs] if isinstance(run_dirs, (str, Path)) else list(run_dirs)
    evals = load_evals(roots)
    result = None
    if plan is not None:
        result, opts = _apply_plan(plan, evals, opts, [Path(r) for r in roots])
    out = Path(out or roots[0])
    out.mkdir(parents=True, exist_ok=True)
    if opts.max_steps is not None:
        evals = evals[evals["timesteps"] <= opts.max_steps].reset_index(drop=True)
        if evals.empty:
            raise UserError(f"no evaluation at or before --max-steps {opts.max_steps}")
    short = ""
    if result is not None:  # the plan's budget: a run short of it would be scored early
        evals, short = _drop_short_runs(evals, result.plan.budget_steps)
    stats = normalise(seed_stats(evals, opts.window), opts.baseline, opts.ref_scores)
    per_env = env_table(stats, [c for c in _SCORE_COLUMNS if c in stats])
    per_env = per_env.merge(curve_best(evals, opts.window), on=["env", "method"], how="left")
    agg = aggregate(stats, opts)
    comparisons = compare_arms(stats, opts)
    md = to_markdown(per_env, agg, opts, stats, comparisons)
    files = [out / "summary.md", out / "per_seed.csv", out / "per_env.csv", out / "aggregates.csv"]
    stats.to_csv(files[1], index=False, quoting=csv.QUOTE_MINIMAL)
    per_env.to_csv(files[2], index=False)
    agg.to_csv(files[3], index=False)
    if not comparisons.empty:
        files.append(out / "comparisons.csv")
        comparisons.to_csv(files[-1], index=False)
    if opts.budgets:
        trend = budget_trend(evals, opts)
        if not trend.empty:
            md += "\n" + budget_markdown(trend, opts) + "\n"
            files.append(out / "budgets.csv")
            trend.to_csv(files[-1], index=False)
    if result is not None:
        from confounded_envs.benchmark.verdict import plan_markdown

        md = plan_markdown(result, opts) + "\n" + _exploratory(short + md)
        files.append(out / "plan_looks.csv")
        pd.DataFrame([vars(lk) for lk in result.looks]).to_csv(files[-1], index=False)
    files[0].write_text(md)
    if plots:
        from confounded_envs.benchmark.plots import (
            plot_aggregates,
            plot_learning_curves,
            plot_profiles,
        )

        files += plot_learning_curves(evals, out)
        files += plot_profiles(stats, out)
        if not agg.empty:
            files.append(plot_aggregates(agg, out / "aggregates.png", baseline=opts.baseline))
    return Summary(stats, per_env, agg, evals, md, files, comparisons, result)
