"""PNG figures next to the tables: learning curves per env, performance profiles per env,
aggregate scores with CIs."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.axes import Axes

# Figure without pyplot renders with the Agg canvas and leaves the caller's pyplot
# backend alone (no display needed on clusters and CI).
from matplotlib.figure import Figure

from confounded_envs.benchmark.config import DISPLAY, order_methods
from confounded_envs.benchmark.stats import METRICS, place_full_runs

__all__ = [
    "draw_curve",
    "plot_learning_curves",
    "plot_profiles",
    "plot_aggregates",
    "profile_shares",
]

PROFILE_METRIC = "final_window"


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def draw_curve(ax: Axes, runs: pd.DataFrame, label: str) -> None:
    """Mean over seeds with a +- std band (sample std, ``ddof=1``; none for one seed), at
    each step over the seeds that reached it. ``runs``: timesteps, seed, mean_return."""
    table = runs.pivot_table(index="timesteps", columns="seed", values="mean_return")
    mean, std = table.mean(axis=1), table.std(axis=1, ddof=1).fillna(0.0)
    x = mean.index.to_numpy()
    (line,) = ax.plot(x, mean.to_numpy(), label=f"{label} (n={table.shape[1]})", lw=1.5)
    ax.fill_between(
        x, (mean - std).to_numpy(), (mean + std).to_numpy(), color=line.get_color(), alpha=0.2, lw=0
    )


def plot_learning_curves(evals: pd.DataFrame, out: str | Path) -> list[Path]:
    """``curves_<env>.png`` per env: evaluation return vs steps, one line per method."""
    out = Path(out)
    evals = place_full_runs(evals)
    paths = []
    for env, df in evals.groupby("env", sort=True):
        fig = Figure(figsize=(6.4, 4.0))
        ax = fig.subplots()
        for method in order_methods(df["method"].unique()):
            draw_curve(ax, df[df["method"] == method], DISPLAY.get(method, method))
        ax.set(title=env, xlabel="environment steps", ylabel="evaluation return")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = out / f"curves_{_safe(env)}.png"
        fig.savefig(path, dpi=120)
        paths.append(path)
    return paths


def profile_shares(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """The performance profile: for each tau, the share of ``scores`` above it."""
    scores, taus = np.asarray(scores, dtype=np.float64), np.asarray(taus, dtype=np.float64)
    return np.asarray((scores[None, :] > taus[:, None]).mean(axis=1))


def _profile(ax: Axes, scores: np.ndarray, taus: np.ndarray, label: str) -> None:
    """One arm's profile as a step line."""
    share = profile_shares(scores, taus)
    ax.step(taus, share, where="post", label=f"{label} (n={scores.size})", lw=1.5)


def plot_profiles(
    per_seed: pd.DataFrame, out: str | Path, metric: str = PROFILE_METRIC
) -> list[Path]:
    """``profile_<env>.png`` per env: the performance profile of ``metric``, i.e. the
    fraction of an arm's runs (seeds) scoring above tau, for tau over the observed range.

    Drawn here rather than with rliable's ``plot_utils``, which draws through pyplot
    (this module leaves the caller's pyplot alone). The profile is the empirical one,
    without bootstrap bands: with a few seeds an arm a band says more about the
    resampling than about the arm.
    """
    out = Path(out)
    paths = []
    for env, df in per_seed.dropna(subset=[metric]).groupby("env", sort=True):
        values = df[metric].to_numpy(dtype=np.float64)
        span = float(values.max() - values.min()) or 1.0
        taus = np.linspace(values.min() - 0.05 * span, values.max() + 0.05 * span, 400)
        fig = Figure(figsize=(6.4, 4.0))
        ax = fig.subplots()
        for method in order_methods(df["method"].unique()):
            scores = df.loc[df["method"] == method, metric].to_numpy(dtype=np.float64)
            _profile(ax, scores, taus, DISPLAY.get(method, method))
        ax.set(title=f"{env}: performance profile", xlabel=f"{metric} (tau)", ylim=(-0.02, 1.02))
        ax.set_ylabel("fraction of runs above tau")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = out / f"profile_{_safe(env)}.png"
        fig.savefig(path, dpi=120)
        paths.append(path)
    return paths


def plot_aggregates(
    agg: pd.DataFrame, path: str | Path, kind: str = "norm_best", baseline: str = "none"
) -> Path:
    """Mean / median / IQM of ``kind`` per method, with their CIs when computed."""
    path = Path(path)
    sub = agg[agg["score"] == kind]
    if sub.empty:
        sub = agg[agg["score"] == agg["score"].iloc[0]]
        kind = str(sub["score"].iloc[0])
    labels = [DISPLAY.get(m, m) for m in sub["method"]]
    y = np.arange(len(sub))
    fig = Figure(figsize=(3.2 * len(METRICS), 0.5 * len(y) + 1.5))
    axes = fig.subplots(1, len(METRICS), sharey=True)
    for ax, name in zip(axes, METRICS, strict=True):
        point = sub[name].to_numpy()
        lo, hi = sub[f"{name}_lo"].to_numpy(), sub[f"{name}_hi"].to_numpy()
        has_ci = np.isfinite(lo) & np.isfinite(hi)
        err = np.vstack([np.where(has_ci, point - lo, 0), np.where(has_ci, hi - point, 0)])
        ax.errorbar(point, y, xerr=err, fmt="o", capsize=4)
        if kind.startswith("norm_"):
            ax.axvline(1.0, color="grey", ls="--", lw=1)  # the baseline's own score
        ax.set(title={"mean": "Mean", "median": "Median", "iqm": "IQM"}[name], yticks=y)
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticklabels(labels)
    axes[0].invert_yaxis()  # table order, top to bottom
    label = f"score / mean {baseline!r} score" if kind.startswith("norm_") else "D4RL score"
    fig.supxlabel(f"{label} ({kind})")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return path
