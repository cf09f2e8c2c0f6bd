"""The markdown of ``summarize``: the per-env, aggregate, comparison and budget tables.

A cell of one seed shows the value and ``(n=1)``, without the ``± 0`` or zero-width
interval that one seed would otherwise print; other seed counts that differ from the
table's usual one are marked ``(n=k)``. Every ``±`` is the sample std over seeds
(``ddof=1``), as the captions say.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pandas as pd

from confounded_envs.benchmark.compare import EXACT_MAX_SPLITS, MC_SPLITS, NO_TEST
from confounded_envs.benchmark.config import DISPLAY, SummaryOptions, order_methods
from confounded_envs.benchmark.stats import FINAL_SHARE, METRICS

__all__ = ["METRIC_NAMES", "to_markdown", "budget_markdown", "comparisons_markdown", "md_table"]

# The compared per-seed metrics, as a caption names them.
METRIC_NAMES = {
    "auc": "AUC (mean evaluation return up to the budget)",
    "final_window": f"final-window mean (last ceil({FINAL_SHARE:.0%}) of the evaluations)",
    "best": "best return (mean of per-seed maxima of the rolling mean)",
    "final": "final return (the last evaluation)",
}
STD_NOTE = "the sample std, ddof=1"

# A cell's formatter: (mean over seeds, their std, or None for one seed) -> text.
Formatter = Callable[[float, "float | None"], str]


def _num(x: float, ref: float | None = None) -> str:
    if x is None or not np.isfinite(x):
        return "-"
    mag = abs(ref if ref is not None else x)
    return f"{x:.0f}" if mag >= 100 else f"{x:.1f}" if mag >= 10 else f"{x:.2f}"


def _pm(mean: float, std: float | None) -> str:
    return _num(mean) if std is None else f"{_num(mean)} ± {_num(std, mean)}"


def _steps(mean: float, std: float | None) -> str:
    return f"{mean:,.0f}" if std is None else f"{mean:,.0f} ± {std:,.0f}"


def _usual_n(n_seeds: pd.Series) -> int:
    """The seed count a table's cells are not marked with: the most common one of
    those above 1 (one seed is always marked), the larger on a tie."""
    multi = n_seeds[n_seeds > 1]
    return int((multi if len(multi) else n_seeds).mode().max())


def _seed_cell(fmt: Formatter, mean: float, std: float, n: int, modal: int) -> str:
    """``mean ± std``, marked with n where it is not the table's usual seed count."""
    if n == 1:
        return f"{fmt(mean, None)} (n=1)"
    cell = fmt(mean, std)
    return cell if n == modal else f"{cell} (n={n})"


def _ci_cell(value: float, lo: float, hi: float, ci: bool) -> str:
    """``1.23 [1.01, 1.40]`` (the interval only with ``ci`` and a finite bound)."""
    cell = f"{value:.2f}"
    return cell + f" [{lo:.2f}, {hi:.2f}]" if ci and np.isfinite(lo) else cell


def md_table(header: list[str], rows: list[list[str]]) -> str:
    """A GitHub markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


def _names(methods: list[str]) -> list[str]:
    return [DISPLAY.get(m, m) for m in methods]


def _env_md(per_env: pd.DataFrame, col: str, fmt: Formatter) -> str:
    methods = order_methods(per_env["method"].unique())
    modal = _usual_n(per_env["n_seeds"])
    rows = []
    for env, g in per_env.groupby("env", sort=True):
        by = g.set_index("method")
        cells = [env]
        for m in methods:
            if m not in by.index or not np.isfinite(by.at[m, f"{col}_mean"]):
                cells.append("-")
                continue
            mean, std = by.at[m, f"{col}_mean"], by.at[m, f"{col}_std"]
            cells.append(_seed_cell(fmt, mean, std, int(by.at[m, "n_seeds"]), modal))
        rows.append(cells)
    return md_table(["Environment"] + _names(methods), rows)


def _agg_cell(r: pd.Series, name: str, ci: bool) -> str:
    cell = _ci_cell(r[name], r[f"{name}_lo"], r[f"{name}_hi"], ci)
    if r["n_runs"] == r["n_envs"]:  # one seed per env: no interval to give
        return f"{cell} (n=1{' per env' if r['n_envs'] > 1 else ''})"
    return cell


def _agg_md(agg: pd.DataFrame, kind: str, ci: bool) -> str:
    sub = agg[agg["score"] == kind]
    rows = []
    for name in METRICS:
        cells = [{"mean": "Mean", "median": "Median", "iqm": "IQM"}[name]]
        cells += [_agg_cell(r, name, ci) for _, r in sub.iterrows()]
        rows.append(cells)
    return md_table(["Normalised"] + _names(list(sub["method"])), rows)


def _window_note(per_seed: pd.DataFrame | None, window: int) -> str:
    """Say when ``window`` is longer than some runs: their "best" is their mean."""
    if per_seed is None or "n_evals" not in per_seed:
        return ""
    short = int((per_seed["n_evals"] < window).sum())
    if not short:
        return ""
    return (
        f" {short} of {len(per_seed)} runs have fewer than {window} evaluations: their best "
        "is the mean of all their evaluations (a smaller --window scores them as the others)."
    )


def _cap(text: str) -> str:
    """The first letter upper case (``str.capitalize`` would lower "AUC")."""
    return text[:1].upper() + text[1:]


def _curve_md(per_env: pd.DataFrame) -> str:
    """The paper's reading of the best return: one value per (env, method), no spread."""
    methods = order_methods(per_env["method"].unique())
    rows = []
    for env, g in per_env.groupby("env", sort=True):
        by = g.set_index("method")["curve_best"]
        rows.append([env] + [_num(by[m]) if m in by.index else "-" for m in methods])
    return md_table(["Environment"] + _names(methods), rows)


def _more_env_tables(per_env: pd.DataFrame, window: int) -> list[str]:
    """The AUC, final-window and paper's-reading tables (when their columns are there)."""
    parts = []
    if "auc_mean" in per_env:
        parts.append(f"## {_cap(METRIC_NAMES['auc'])}\n\n" + _env_md(per_env, "auc", _pm))
    if "final_window_mean" in per_env:
        name = _cap(METRIC_NAMES["final_window"])
        parts.append(f"## {name}\n\n" + _env_md(per_env, "final_window", _pm))
    if "curve_best" in per_env:
        parts.append(
            "## Best return, the paper's reading\n\nThe mean over seeds of the evaluation "
            f"returns at each step, rolling mean over {window} evaluations, then max (one "
            "value per arm; the best-return table above averages each seed's own max).\n\n"
            + _curve_md(per_env)
        )
    return parts


def _d4rl_section(per_env: pd.DataFrame, opts: SummaryOptions) -> str:
    """The D4RL-normalised table with its source, or why there is none; envs without
    reference scores are named with the reason (raw returns only there)."""
    from confounded_envs.benchmark.refscores import missing_refs

    source = opts.ref_source or "the given reference scores"
    missing = missing_refs(per_env["env"], opts.ref_scores, opts.ref_missing, source)
    why = "".join(f"\n- `{env}`: {reason}" for env, reason in missing.items())
    head = "## D4RL-normalised best return per env\n\n"
    if "d4rl_best_mean" not in per_env or len(missing) == per_env["env"].nunique():
        return head + "None: raw returns only, as no env here has both reference scores." + why
    text = head + f"100 (R - min) / (max - min), with min and max from {source}."
    if why:
        text += "\nRaw returns only (no reference scores) for:" + why
    return text + "\n\n" + _env_md(per_env, "d4rl_best", _pm)


def to_markdown(
    per_env: pd.DataFrame,
    agg: pd.DataFrame,
    opts: SummaryOptions,
    per_seed: pd.DataFrame | None = None,
    comparisons: pd.DataFrame | None = None,
) -> str:
    """The tables of ``summarize``; ``per_seed`` (its ``n_evals``) lets the caption say
    when runs are shorter than the smoothing window; ``comparisons`` (from
    :func:`~confounded_envs.benchmark.compare.compare_arms`) adds their section last."""
    w, pct = opts.window, int(round(opts.confidence * 100))
    upto = f" Evaluations up to step {opts.max_steps:,}." if opts.max_steps else ""
    parts = [
        f"## Best evaluation return\n\nRolling mean over {w} evaluations, then max; "
        f"mean ± std over seeds ({STD_NOTE}).{upto}{_window_note(per_seed, w)}\n\n"
        + _env_md(per_env, "best", _pm),
        "## Final evaluation return\n\n" + _env_md(per_env, "final", _pm),
        "## Steps to the best evaluation\n\n" + _env_md(per_env, "steps_to_best", _steps),
        *_more_env_tables(per_env, w),
    ]
    titles = {
        "norm_best": f"Best return normalised by the {opts.baseline!r} baseline",
        "norm_final": f"Final return normalised by the {opts.baseline!r} baseline",
        "d4rl_best": "D4RL-normalised best return (100 (R - min) / (max - min))",
        "d4rl_final": "D4RL-normalised final return",
    }
    parts.append(_d4rl_section(per_env, opts))
    ci_note = f" with {pct}% stratified-bootstrap CIs ({opts.reps} reps)" if opts.ci else ""
    for kind in agg["score"].unique() if not agg.empty else []:
        parts.append(
            f"## {titles.get(kind, kind)}\n\nMean, median (of per-env means) and "
            f"IQM over envs and seeds{ci_note}.\n\n" + _agg_md(agg, kind, opts.ci)
        )
    if comparisons is not None and not comparisons.empty:
        parts.append(comparisons_markdown(comparisons, opts))
    return "\n\n".join(parts) + "\n"


def _budget_best_md(g: pd.DataFrame, methods: list[str]) -> str:
    by = g.set_index(["budget", "method"])
    modal = _usual_n(g["n_seeds"])
    rows = []
    for b in sorted(g["budget"].unique()):
        cells = [f"{b:,}"]
        for m in methods:
            if (b, m) not in by.index:
                cells.append("-")
                continue
            r = by.loc[(b, m)]
            cells.append(_seed_cell(_pm, r["best_mean"], r["best_std"], int(r["n_seeds"]), modal))
        rows.append(cells)
    return md_table(["Steps"] + _names(methods), rows)


def _budget_norm_md(trend: pd.DataFrame, methods: list[str], ci: bool) -> str:
    norm = trend.drop_duplicates(["budget", "method"]).set_index(["budget", "method"])
    one_seed = trend.groupby(["budget", "method"])["n_seeds"].max() == 1
    rows = []
    for b in sorted(trend["budget"].unique()):
        cells = [f"{b:,}"]
        for m in methods:
            r = norm.loc[(b, m)] if (b, m) in norm.index else None
            if r is None or not np.isfinite(r["norm_mean"]):
                cells.append("-")
                continue
            cell = _ci_cell(r["norm_mean"], r["norm_lo"], r["norm_hi"], ci)
            cells.append(f"{cell} (n=1)" if one_seed[(b, m)] else cell)
        rows.append(cells)
    return md_table(["Steps"] + _names(methods), rows)


def budget_markdown(trend: pd.DataFrame, opts: SummaryOptions) -> str:
    """The "Budget trend" section from :func:`~confounded_envs.benchmark.stats.budget_trend`."""
    methods = order_methods(trend["method"].unique())
    parts = [
        f"Best return, {env}:\n\n" + _budget_best_md(g, methods)
        for env, g in trend.groupby("env", sort=True)
    ]
    parts.append(
        f"Best return normalised by the {opts.baseline!r} baseline, mean over envs and "
        "seeds:\n\n" + _budget_norm_md(trend, methods, opts.ci)
    )
    return "## Budget trend\n\nThe runs scored as they were at each budget " + (
        "(evaluations up to that step).\n\n" + "\n\n".join(parts)
    )


def _p(x: float) -> str:
    """A p-value: 3 decimals, or the power of ten below 0.001."""
    if x is None or not np.isfinite(x):
        return "-"
    return f"{x:.3f}" if x >= 0.001 else f"{x:.1e}"


def _comparison_row(r: pd.Series) -> list[str]:
    """One comparison's cells; point values and "no test possible" below 2 seeds an arm."""
    name = f"{DISPLAY.get(r['arm'], r['arm'])} − {DISPLAY.get(r['vs'], r['vs'])}"
    cells = [name, f"{r['n_a']} vs {r['n_b']}"]
    if r["note"] == NO_TEST:
        return cells + [_num(r["diff"]), NO_TEST, "-", "-", f"{r['poi']:.2f}", "-"]
    diff = f"{_num(r['diff'])} [{_num(r['diff_lo'], r['diff'])}, {_num(r['diff_hi'], r['diff'])}]"
    welch = (
        "-"
        if not np.isfinite(r["welch_t"])
        else (f"{r['welch_t']:.2f} ({r['welch_df']:.1f}), {_p(r['welch_p'])}")
    )
    how = "exact" if r["perm_exact"] else "MC"
    perm = f"{_p(r['perm_p_greater'])} / {_p(r['perm_p_two'])} ({how})"
    return cells + [
        diff,
        welch,
        perm,
        _ci_cell(r["poi"], r["poi_lo"], r["poi_hi"], True),
        _p(r["holm_p"]),
    ]


def comparisons_markdown(comparisons: pd.DataFrame, opts: SummaryOptions) -> str:
    """The "Comparisons" section from :func:`~confounded_envs.benchmark.compare.compare_arms`."""
    if comparisons.empty:
        return ""
    pct = int(round(opts.confidence * 100))
    poi_ci = f"its {pct}% stratified-bootstrap CI from rliable" if opts.ci else "no CI (--no-ci)"
    head = (
        "## Comparisons between arms\n\n"
        f"Per seed: {', '.join(METRIC_NAMES[m] for m in comparisons['metric'].unique())}. "
        f"Difference of the arms' means with a {pct}% percentile bootstrap CI ({opts.reps} "
        "reps, each arm's seeds resampled independently); Welch's t (df), two-sided p; the "
        "permutation p of the difference of means, one-sided (arm above the other) / "
        f"two-sided, exact over every split of the pooled seeds up to {EXACT_MAX_SPLITS:,} "
        f"splits, else Monte Carlo (MC) over {MC_SPLITS:,} random splits; the probability of "
        f"improvement P(arm > other) with {poi_ci}; Holm's adjustment of the two-sided "
        "permutation p over the comparisons of each table. An arm with fewer than 2 seeds: "
        f"point values, {NO_TEST!r}."
    )
    header = [
        "Comparison",
        "Seeds",
        "Difference [CI]",
        "Welch t (df), p",
        "Permutation p (one-sided / two-sided)",
        "P(improvement) [CI]",
        "Holm p",
    ]
    parts = [head]
    for (env, metric), g in comparisons.groupby(["env", "metric"], sort=False):
        rows = [_comparison_row(r) for _, r in g.iterrows()]
        parts.append(f"{env}, {METRIC_NAMES.get(metric, metric)}:\n\n" + md_table(header, rows))
    return "\n\n".join(parts)
