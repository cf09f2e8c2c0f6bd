"""The statistics of the tables: per-seed scores, per-env means, aggregates and their CIs.

Per (env, method, seed), from the evaluation mean returns:

- **best**: smoothed by a rolling mean over ``window`` evaluations (only full windows;
  the whole run when it has fewer), then the max;
- **final**: the mean return of the last evaluation;
- **steps to best**: the timesteps at the end of the best window;
- **auc**: the mean of all its evaluations (the area under the learning curve, per
  evaluation; the caller cuts the runs at the budget first);
- **final_window**: the mean of the last ``ceil(10%)`` of its evaluations (at least one).

Per (env, method): mean +- std over seeds (sample std, ``ddof=1``; NaN for one seed),
and the paper's reading of the best return, :func:`curve_best`: the max of the
seed-mean curve smoothed the same way (a per-arm number, not a per-seed one). Across envs,
per method: mean, median and IQM of a normalised score with stratified-bootstrap CIs
from rliable; the median is that of per-env means and the IQM that of all (env, seed)
scores, as in rliable.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from confounded_envs.benchmark.config import SummaryOptions, order_methods
from confounded_envs.benchmark.envs import base_id_of
from confounded_envs.benchmark.refscores import normalise

__all__ = [
    "METRICS",
    "RLIABLE_MISSING",
    "aggregate",
    "budget_trend",
    "curve_best",
    "env_table",
    "final_window",
    "final_window_size",
    "place_full_runs",
    "seed_stats",
]

RLIABLE_MISSING = (
    "confidence intervals need rliable: pip install 'confounded-envs[benchmark]' "
    "(or pass --no-ci for point estimates only)"
)
METRICS = ("mean", "median", "iqm")
# The share of a run's last evaluations that make its final-window mean.
FINAL_SHARE = 0.1


# -- per seed and per env ----------------------------------------------------------------
def final_window_size(n: int, share: float = FINAL_SHARE) -> int:
    """How many of ``n`` evaluations the final window holds: ``ceil(share * n)``, at least 1.

    ``ceil`` of an exact decimal product can land one above it in floating point
    (``0.1 * 30`` is ``3.0000000000000004``), so the count is rounded first.

    >>> final_window_size(75), final_window_size(30), final_window_size(25)
    (8, 3, 3)
    """
    return max(1, math.ceil(round(share * n, 9)))


def final_window(returns: np.ndarray, share: float = FINAL_SHARE) -> float:
    """The mean of the last :func:`final_window_size` evaluations."""
    n = len(returns)
    return float(np.mean(returns[n - final_window_size(n, share) :]))


def _smoothed(r: np.ndarray, window: int) -> np.ndarray:
    """Rolling mean over ``window`` evaluations (full windows only; NaN before the
    first), or over all of them when there are fewer."""
    w = min(window, len(r))
    return np.asarray(pd.Series(r).rolling(w, min_periods=w).mean().to_numpy())


def _one_seed(df: pd.DataFrame, window: int) -> dict[str, Any]:
    r = df["mean_return"].to_numpy(dtype=np.float64)
    smooth = _smoothed(r, window)
    i = int(np.nanargmax(smooth))
    return {
        "best": float(smooth[i]),
        "final": float(r[-1]),
        "steps_to_best": int(df["timesteps"].iloc[i]),
        "auc": float(r.mean()),
        "final_window": final_window(r),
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


def env_table(
    stats: pd.DataFrame, columns: Sequence[str] = ("best", "final", "steps_to_best")
) -> pd.DataFrame:
    """Mean and sample std (``ddof=1``; NaN for one seed) over seeds of each column,
    per (env, method)."""
    g = stats.groupby(["env", "method"])
    out = g.size().rename("n_seeds").to_frame()
    for col in columns:
        if col in stats:
            out[f"{col}_mean"] = g[col].mean()
            out[f"{col}_std"] = g[col].std(ddof=1)
    return out.reset_index()


def curve_best(evals: pd.DataFrame, window: int = 10) -> pd.DataFrame:
    """The paper's reading of the best return, per (env, method): the mean over seeds
    of the evaluation returns at each step (over the seeds that reached it), smoothed
    as :func:`seed_stats` smooths one run, then its max.

    Columns: env, method, curve_best, curve_best_steps (the step ending the best window).
    Unlike the mean of per-seed maxima, the seeds' peaks must coincide to count: with
    the same evaluation steps in every seed, this is never above that mean.
    """
    rows = []
    for (env, method), runs in place_full_runs(evals).groupby(["env", "method"], sort=True):
        curve = runs.groupby("timesteps")["mean_return"].mean().sort_index()
        smooth = _smoothed(curve.to_numpy(dtype=np.float64), window)
        i = int(np.nanargmax(smooth))
        rows.append(
            {
                "env": env,
                "method": method,
                "curve_best": float(smooth[i]),
                "curve_best_steps": int(curve.index[i]),
            }
        )
    return pd.DataFrame(rows)


# -- across envs -------------------------------------------------------------------------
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


def rliable_interval(data: Any, metric: Any, reps: int, confidence: float, seed: int) -> np.ndarray:
    """rliable's stratified-bootstrap interval of ``metric`` on ``data`` (one task's scores,
    or a tuple of them), shape ``(2, ...)``: lower and upper bounds.

    Raises:
        ImportError: rliable is not installed, naming the extra to install.
    """
    try:
        from rliable import library as rly
    except ImportError as e:
        raise ImportError(RLIABLE_MISSING) from e
    # NOTE: rliable 1.2's bootstraps (StratifiedBootstrap and, for the per-env lists and
    # two-arm tuples this package passes, StratifiedIndependentBootstrap) resample with
    # np.random.choice, numpy's global stream, whatever random_state says: unseeded, the
    # same table gave other CIs on each run. So the global stream is seeded for the call
    # and given back as it was; random_state stays for a rliable that honours it.
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():
            # rliable passes arch a RandomState, which arch deprecates; the CIs are the same.
            warnings.filterwarnings("ignore", message="random_state is deprecated")
            _, ci = rly.get_interval_estimates(
                {"m": data},
                metric,
                reps=reps,
                confidence_interval_size=confidence,
                random_state=np.random.RandomState(seed),
            )
    finally:
        np.random.set_state(saved)
    return np.asarray(ci["m"])


def _intervals(per_env: list[np.ndarray], opts: SummaryOptions) -> np.ndarray:
    # (2, 3): lower and upper bound of each metric
    return rliable_interval(per_env, _aggregates, opts.reps, opts.confidence, opts.seed)


def aggregate(scores: pd.DataFrame, opts: SummaryOptions) -> pd.DataFrame:
    """Normalised mean / median / IQM (and CIs) per (score kind, method).

    With one seed per env there is nothing to resample (the stratified bootstrap
    draws within each env), so no interval is given (NaN) rather than a zero-width one.
    """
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
            one_seed = row["n_runs"] == row["n_envs"]
            ci = _intervals(per_env, opts) if opts.ci and not one_seed else np.full((2, 3), np.nan)
            for j, name in enumerate(METRICS):
                row.update({name: point[j], f"{name}_lo": ci[0, j], f"{name}_hi": ci[1, j]})
            rows.append(row)
    return pd.DataFrame(rows)


def budget_trend(evals: pd.DataFrame, opts: SummaryOptions) -> pd.DataFrame:
    """Best return per (budget, env, method), and its normalised mean with CI per
    (budget, method): the runs scored as ``summarize`` with ``max_steps=budget``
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
