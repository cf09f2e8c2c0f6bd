"""The paper's tables from a results tree.

Per (env, method, seed), from ``eval.csv``:

- **best**: the evaluation mean returns smoothed by a rolling mean over ``window``
  evaluations (only full windows; the whole run when it has fewer), then the max;
- **final**: the mean return of the last evaluation;
- **steps to best**: the timesteps at the end of the best window.

Per (env, method): mean +- std over seeds (population std, ``ddof=0``). Across
envs, per method: normalised mean, median and IQM of ``score / mean baseline
score`` of that env (baseline: the ``none`` row), with stratified-bootstrap CIs
from rliable; the median is that of per-env means and the IQM that of all
(env, seed) scores, as in rliable. With reference scores, also the D4RL-style
score ``100 * (R - ref_min) / (ref_max - ref_min)``.

``full`` runs live under the base task and are shown in the row of every
confounded env of that task.
"""

from __future__ import annotations

import csv
import json
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from confounded_envs.benchmark.config import BASELINE
from confounded_envs.benchmark.envs import base_id_of
from confounded_envs.benchmark.results import EVAL_FILE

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
    "summarize",
]

RLIABLE_MISSING = (
    "confidence intervals need rliable: pip install 'confounded-envs[benchmark]' "
    "(or pass --no-ci for point estimates only)"
)
# The paper's column order, then anything else (e.g. your own algorithm) alphabetically.
METHOD_ORDER = ("full", "none", "cql", "trex", "framestack", "causal")
DISPLAY = {
    "full": "Full State SAC",
    "none": "SAC Baseline",
    "cql": "CQL PBRS",
    "trex": "T-REX PBRS",
    "framestack": "Frame-stack SAC",
    "causal": "Causal PBRS",
}
METRICS = ("mean", "median", "iqm")


@dataclass
class SummaryOptions:
    """How ``summarize`` scores runs."""

    window: int = 10
    baseline: str = BASELINE
    ci: bool = True
    reps: int = 2000
    confidence: float = 0.95
    seed: int = 0
    ref_scores: dict[str, tuple[float, float]] = field(default_factory=dict)
    # Only evaluations at or before this step count: the tables of a given budget,
    # reproducible from runs that have since gone further.
    max_steps: int | None = None
    # Also score the runs as they were at each of these steps: how a comparison moves
    # with the training budget (the "Budget trend" tables, budgets.csv).
    budgets: tuple[int, ...] = ()


@dataclass
class Summary:
    """The tables ``summarize`` writes, as DataFrames, and the markdown it prints."""

    per_seed: pd.DataFrame
    per_env: pd.DataFrame
    aggregates: pd.DataFrame
    evals: pd.DataFrame
    markdown: str
    files: list[Path] = field(default_factory=list)


# -- loading ---------------------------------------------------------------------------
def load_evals(run_dirs: str | Path | Sequence[str | Path]) -> pd.DataFrame:
    """Every ``<env>/<method>/seed<k>/eval.csv`` below the run dirs, in one long table.

    Columns: env, method, seed, timesteps, mean_return.
    """
    roots = [run_dirs] if isinstance(run_dirs, (str, Path)) else list(run_dirs)
    frames = []
    for root in roots:
        for path in sorted(Path(root).glob(f"*/*/seed*/{EVAL_FILE}")):
            df = pd.read_csv(path, usecols=["timesteps", "mean_return"])
            if df.empty:
                continue
            seed_dir, method_dir = path.parent, path.parent.parent
            df = df.drop_duplicates("timesteps", keep="last").sort_values("timesteps")
            df.insert(0, "seed", int(seed_dir.name.removeprefix("seed")))
            df.insert(0, "method", method_dir.name)
            df.insert(0, "env", method_dir.parent.name)
            frames.append(df)
    if not frames:
        raise FileNotFoundError(f"no <env>/<method>/seed<k>/{EVAL_FILE} below {roots}")
    return pd.concat(frames, ignore_index=True)


# -- per seed and per env ----------------------------------------------------------------
def _one_seed(df: pd.DataFrame, window: int) -> dict[str, Any]:
    r = df["mean_return"].to_numpy(dtype=np.float64)
    w = min(window, len(r))
    smooth = pd.Series(r).rolling(w, min_periods=w).mean().to_numpy()
    i = int(np.nanargmax(smooth))
    return {
        "best": float(smooth[i]),
        "final": float(r[-1]),
        "steps_to_best": int(df["timesteps"].iloc[i]),
        "n_evals": len(r),
        "last_timesteps": int(df["timesteps"].iloc[-1]),
    }


def place_full_runs(stats: pd.DataFrame) -> pd.DataFrame:
    """Copy each base task's ``full`` runs into the rows of its confounded envs."""
    full = stats[stats["method"] == "full"]
    rest = stats[stats["method"] != "full"]
    envs = rest["env"].unique()
    placed = []
    for base, runs in full.groupby("env"):
        targets = [e for e in envs if e != base and base_id_of(e) == base] or [base]
        placed += [runs.assign(env=e) for e in targets]
    return pd.concat([rest, *placed], ignore_index=True)


def seed_stats(evals: pd.DataFrame, window: int = 10) -> pd.DataFrame:
    """Best / final / steps-to-best per (env, method, seed)."""
    rows = [
        {"env": e, "method": m, "seed": int(s), **_one_seed(g, window)}
        for (e, m, s), g in evals.groupby(["env", "method", "seed"], sort=True)
    ]
    return place_full_runs(pd.DataFrame(rows))


def order_methods(methods: Sequence[str]) -> list[str]:
    known = [m for m in METHOD_ORDER if m in methods]
    return known + sorted(m for m in set(methods) if m not in METHOD_ORDER)


def env_table(
    stats: pd.DataFrame, columns: Sequence[str] = ("best", "final", "steps_to_best")
) -> pd.DataFrame:
    """Mean and std over seeds of each column, per (env, method)."""
    g = stats.groupby(["env", "method"])
    out = g.size().rename("n_seeds").to_frame()
    for col in columns:
        if col in stats:
            out[f"{col}_mean"] = g[col].mean()
            out[f"{col}_std"] = g[col].std(ddof=0)
    return out.reset_index()


# -- normalised scores -------------------------------------------------------------------
def normalise(
    stats: pd.DataFrame,
    baseline: str = BASELINE,
    ref_scores: dict[str, tuple[float, float]] | None = None,
) -> pd.DataFrame:
    """Add ``norm_best``/``norm_final`` (score / mean baseline score of the env) and, with
    reference scores, ``d4rl_best``/``d4rl_final``."""
    stats = stats.copy()
    base = stats[stats["method"] == baseline].groupby("env")[["best", "final"]].mean()
    for col in ("best", "final"):
        denom = stats["env"].map(base[col]) if not base.empty else np.nan
        stats[f"norm_{col}"] = stats[col] / denom
    bad = base[(base <= 0).any(axis=1)].index.tolist()
    if bad:
        warnings.warn(
            f"baseline {baseline!r} has a mean score <= 0 on {bad}: ratios to it "
            "are not meaningful there",
            stacklevel=2,
        )
    missing = sorted(set(stats["env"]) - set(base.index))
    if missing:
        warnings.warn(
            f"no {baseline!r} runs for {missing}: no normalised score there", stacklevel=2
        )
    if ref_scores:
        lo_hi = stats["env"].map(lambda e: _ref_for(e, ref_scores))
        lo = lo_hi.map(lambda r: r[0] if r else np.nan)
        hi = lo_hi.map(lambda r: r[1] if r else np.nan)
        for col in ("best", "final"):
            stats[f"d4rl_{col}"] = 100.0 * (stats[col] - lo) / (hi - lo)
    return stats


def _ref_for(env: str, refs: dict[str, tuple[float, float]]) -> tuple[float, float] | None:
    """Reference scores of an env: its own ID first, then its base task."""
    return refs.get(env) or refs.get(base_id_of(env))


def _per_env(scores: pd.DataFrame, col: str) -> list[np.ndarray]:
    valid = scores.dropna(subset=[col])
    return [g[col].to_numpy(dtype=np.float64) for _, g in valid.groupby("env", sort=True)]


def _aggregates(*per_env: np.ndarray) -> np.ndarray:
    """[mean, median, IQM] of per-env score arrays (runs may differ per env), as rliable."""
    means = np.array([a.mean() for a in per_env])
    from scipy.stats import trim_mean

    return np.array(
        [means.mean(), np.median(means), trim_mean(np.concatenate(per_env), proportiontocut=0.25)]
    )


def _intervals(per_env: list[np.ndarray], opts: SummaryOptions) -> np.ndarray:
    try:
        from rliable import library as rly
    except ImportError as e:
        raise ImportError(RLIABLE_MISSING) from e
    with warnings.catch_warnings():
        # rliable passes arch a RandomState, which arch deprecates; the CIs are the same.
        warnings.filterwarnings("ignore", message="random_state is deprecated")
        _, ci = rly.get_interval_estimates(
            {"m": per_env},
            _aggregates,
            reps=opts.reps,
            confidence_interval_size=opts.confidence,
            random_state=np.random.RandomState(opts.seed),
        )
    return np.asarray(ci["m"])  # (2, 3): lower and upper bound of each metric


def aggregate(scores: pd.DataFrame, opts: SummaryOptions) -> pd.DataFrame:
    """Normalised mean / median / IQM (and CIs) per (score kind, method)."""
    rows = []
    kinds = [c for c in scores.columns if c.startswith(("norm_", "d4rl_"))]
    for kind in kinds:
        for method in order_methods(scores["method"].unique()):
            per_env = _per_env(scores[scores["method"] == method], kind)
            if not per_env:
                continue
            row: dict[str, Any] = {
                "score": kind,
                "method": method,
                "n_envs": len(per_env),
                "n_runs": int(sum(a.size for a in per_env)),
            }
            point = _aggregates(*per_env)
            ci = _intervals(per_env, opts) if opts.ci else np.full((2, 3), np.nan)
            for j, name in enumerate(METRICS):
                row.update({name: point[j], f"{name}_lo": ci[0, j], f"{name}_hi": ci[1, j]})
            rows.append(row)
    return pd.DataFrame(rows)


def budget_trend(evals: pd.DataFrame, opts: SummaryOptions) -> pd.DataFrame:
    """Best return per (budget, env, method), and its normalised mean with CI per
    (budget, method): the runs scored as :func:`summarize` with ``max_steps=budget``
    would score them, for each of ``opts.budgets``.

    Columns: budget, env, method, n_seeds, best_mean, best_std, and (repeated on the
    rows of a method) norm_mean, norm_lo, norm_hi over envs and seeds.
    """
    rows = []
    for budget in sorted(set(opts.budgets)):
        sub = evals[evals["timesteps"] <= budget]
        if sub.empty:
            continue
        stats = normalise(seed_stats(sub, opts.window), opts.baseline)
        agg = aggregate(stats[["env", "method", "seed", "norm_best"]], opts)
        agg = agg.set_index("method") if not agg.empty else agg
        for _, r in env_table(stats, ["best"]).iterrows():
            a = agg.loc[r["method"]] if r["method"] in agg.index else None
            rows.append(
                {
                    "budget": budget,
                    "env": r["env"],
                    "method": r["method"],
                    "n_seeds": int(r["n_seeds"]),
                    "best_mean": r["best_mean"],
                    "best_std": r["best_std"],
                    **{
                        f"norm_{k}": (a[name] if a is not None else np.nan)
                        for k, name in (("mean", "mean"), ("lo", "mean_lo"), ("hi", "mean_hi"))
                    },
                }
            )
    return pd.DataFrame(rows)


def _budget_md(trend: pd.DataFrame, opts: SummaryOptions) -> str:
    methods = order_methods(trend["method"].unique())
    names = [DISPLAY.get(m, m) for m in methods]
    parts = []
    for env, g in trend.groupby("env", sort=True):
        by = g.set_index(["budget", "method"])
        rows = [
            [f"{b:,}"]
            + [
                _pm(by.at[(b, m), "best_mean"], by.at[(b, m), "best_std"])
                if (b, m) in by.index
                else "-"
                for m in methods
            ]
            for b in sorted(g["budget"].unique())
        ]
        parts.append(f"Best return, {env}:\n\n" + _md_table(["Steps"] + names, rows))
    norm = trend.drop_duplicates(["budget", "method"]).set_index(["budget", "method"])
    rows = []
    for b in sorted(trend["budget"].unique()):
        cells = [f"{b:,}"]
        for m in methods:
            r = norm.loc[(b, m)] if (b, m) in norm.index else None
            if r is None or not np.isfinite(r["norm_mean"]):
                cells.append("-")
            else:
                cells.append(_ci_cell(r["norm_mean"], r["norm_lo"], r["norm_hi"], opts.ci))
        rows.append(cells)
    parts.append(
        f"Best return normalised by the {opts.baseline!r} baseline, mean over envs and "
        "seeds:\n\n" + _md_table(["Steps"] + names, rows)
    )
    return "## Budget trend\n\nThe runs scored as they were at each budget " + (
        "(evaluations up to that step).\n\n" + "\n\n".join(parts)
    )


# -- reference scores --------------------------------------------------------------------
def load_ref_scores(path: str | Path) -> dict[str, tuple[float, float]]:
    """``{"Hopper-v5": {"min": -20, "max": 3234}, ...}`` (keys: env IDs or base tasks;
    ``ref_min_score``/``ref_max_score`` are accepted as the Minari spelling)."""
    data = json.loads(Path(path).read_text())
    return {k: _min_max(v, f"{path}[{k!r}]") for k, v in data.items()}


def _min_max(v: dict[str, Any], where: str) -> tuple[float, float]:
    lo, hi = v.get("min", v.get("ref_min_score")), v.get("max", v.get("ref_max_score"))
    if lo is None or hi is None:
        raise ValueError(f"{where} needs 'min' and 'max' (or ref_min_score/ref_max_score)")
    if float(hi) == float(lo):
        raise ValueError(f"{where}: min and max are equal")
    return float(lo), float(hi)


def ref_scores_from_minari(spec: str) -> dict[str, tuple[float, float]]:
    """``"[KEY=]DATASET_ID"``: the ref scores of a local Minari dataset, keyed by KEY or by
    the ID of the env the dataset was recorded on.

    Raises:
        ImportError: minari is not installed (use ``--ref-scores FILE.json`` instead).
    """
    key, _, dataset_id = spec.rpartition("=")
    try:
        import minari
    except ImportError as e:
        raise ImportError(
            "--ref-minari needs minari: pip install 'minari[hdf5]', or give the "
            "scores as --ref-scores FILE.json"
        ) from e
    ds = minari.load_dataset(dataset_id)
    meta = ds.storage.metadata
    if not key:
        spec_ = getattr(ds, "env_spec", None)
        key = getattr(spec_, "id", None)
        if not key:
            raise ValueError(f"dataset {dataset_id} names no env; pass KEY={dataset_id}")
    return {key: _min_max(meta, f"Minari dataset {dataset_id}")}


# -- markdown ----------------------------------------------------------------------------
def _num(x: float, ref: float | None = None) -> str:
    if x is None or not np.isfinite(x):
        return "-"
    mag = abs(ref if ref is not None else x)
    return f"{x:.0f}" if mag >= 100 else f"{x:.1f}" if mag >= 10 else f"{x:.2f}"


def _pm(mean: float, std: float) -> str:
    return f"{_num(mean)} ± {_num(std, mean)}"


def _ci_cell(value: float, lo: float, hi: float, ci: bool) -> str:
    """``1.23 [1.01, 1.40]`` (the interval only with ``ci`` and a finite bound)."""
    cell = f"{value:.2f}"
    return cell + f" [{lo:.2f}, {hi:.2f}]" if ci and np.isfinite(lo) else cell


def _md_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


def _env_md(per_env: pd.DataFrame, col: str, fmt: Callable[[float, float], str]) -> str:
    methods = order_methods(per_env["method"].unique())
    modal = int(per_env["n_seeds"].mode().iloc[0])
    rows = []
    for env, g in per_env.groupby("env", sort=True):
        by = g.set_index("method")
        cells = [env]
        for m in methods:
            if m not in by.index or not np.isfinite(by.at[m, f"{col}_mean"]):
                cells.append("-")
                continue
            cell = fmt(by.at[m, f"{col}_mean"], by.at[m, f"{col}_std"])
            n = int(by.at[m, "n_seeds"])
            cells.append(cell if n == modal else f"{cell} (n={n})")
        rows.append(cells)
    return _md_table(["Environment"] + [DISPLAY.get(m, m) for m in methods], rows)


def _agg_md(agg: pd.DataFrame, kind: str, ci: bool) -> str:
    sub = agg[agg["score"] == kind]
    methods = list(sub["method"])
    rows = []
    for name in METRICS:
        cells = [{"mean": "Mean", "median": "Median", "iqm": "IQM"}[name]]
        for _, r in sub.iterrows():
            cells.append(_ci_cell(r[name], r[f"{name}_lo"], r[f"{name}_hi"], ci))
        rows.append(cells)
    return _md_table(["Normalised"] + [DISPLAY.get(m, m) for m in methods], rows)


def to_markdown(per_env: pd.DataFrame, agg: pd.DataFrame, opts: SummaryOptions) -> str:
    steps = lambda m, s: f"{m:,.0f} ± {s:,.0f}"  # noqa: E731
    w, pct = opts.window, int(round(opts.confidence * 100))
    upto = f" Evaluations up to step {opts.max_steps:,}." if opts.max_steps else ""
    parts = [
        f"## Best evaluation return\n\nRolling mean over {w} evaluations, then max; "
        f"mean ± std over seeds.{upto}\n\n" + _env_md(per_env, "best", _pm),
        "## Final evaluation return\n\n" + _env_md(per_env, "final", _pm),
        "## Steps to the best evaluation\n\n" + _env_md(per_env, "steps_to_best", steps),
    ]
    titles = {
        "norm_best": f"Best return normalised by the {opts.baseline!r} baseline",
        "norm_final": f"Final return normalised by the {opts.baseline!r} baseline",
        "d4rl_best": "D4RL-normalised best return (100 (R - min) / (max - min))",
        "d4rl_final": "D4RL-normalised final return",
    }
    if "d4rl_best_mean" in per_env:
        parts.append(
            "## D4RL-normalised best return per env\n\n" + _env_md(per_env, "d4rl_best", _pm)
        )
    ci_note = f" with {pct}% stratified-bootstrap CIs ({opts.reps} reps)" if opts.ci else ""
    for kind in agg["score"].unique() if not agg.empty else []:
        parts.append(
            f"## {titles.get(kind, kind)}\n\nMean, median (of per-env means) and "
            f"IQM over envs and seeds{ci_note}.\n\n" + _agg_md(agg, kind, opts.ci)
        )
    return "\n\n".join(parts) + "\n"


# -- the command -------------------------------------------------------------------------
def summarize(
    run_dirs: str | Path | Sequence[str | Path],
    out: str | Path | None = None,
    opts: SummaryOptions | None = None,
    plots: bool = True,
) -> Summary:
    """Compute every table, write them (markdown + CSV, and PNG plots) to ``out``.

    ``out`` defaults to the first run dir.
    """
    opts = opts or SummaryOptions()
    roots = [run_dirs] if isinstance(run_dirs, (str, Path)) else list(run_dirs)
    out = Path(out or roots[0])
    out.mkdir(parents=True, exist_ok=True)
    evals = load_evals(roots)
    if opts.max_steps is not None:
        evals = evals[evals["timesteps"] <= opts.max_steps].reset_index(drop=True)
        if evals.empty:
            raise ValueError(f"no evaluation at or before --max-steps {opts.max_steps}")
    stats = normalise(seed_stats(evals, opts.window), opts.baseline, opts.ref_scores)
    score_cols = [
        c for c in ("best", "final", "steps_to_best", "d4rl_best", "d4rl_final") if c in stats
    ]
    per_env = env_table(stats, score_cols)
    agg = aggregate(stats, opts)
    md = to_markdown(per_env, agg, opts)
    files = [out / "summary.md", out / "per_seed.csv", out / "per_env.csv", out / "aggregates.csv"]
    stats.to_csv(files[1], index=False, quoting=csv.QUOTE_MINIMAL)
    per_env.to_csv(files[2], index=False)
    agg.to_csv(files[3], index=False)
    if opts.budgets:
        trend = budget_trend(evals, opts)
        if not trend.empty:
            md += "\n" + _budget_md(trend, opts) + "\n"
            files.append(out / "budgets.csv")
            trend.to_csv(files[-1], index=False)
    files[0].write_text(md)
    if plots:
        from confounded_envs.benchmark.plots import plot_aggregates, plot_learning_curves

        files += plot_learning_curves(evals, out)
        if not agg.empty:
            files.append(plot_aggregates(agg, out / "aggregates.png", baseline=opts.baseline))
    return Summary(stats, per_env, agg, evals, md, files)
