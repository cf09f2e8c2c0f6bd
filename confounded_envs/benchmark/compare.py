"""Two-arm comparisons of per-seed scores: the tests behind the "Comparisons" tables.

For two arms' per-seed scores ``a`` and ``b`` (statistic: ``mean(a) - mean(b)``):

- :func:`bootstrap_diff_ci`: a percentile bootstrap CI of the difference, resampling
  each arm's seeds independently (the arms are independent samples);
- :func:`welch`: Welch's t (unequal variances), from scipy;
- :func:`permutation_test`: the permutation p over the splits of the pooled seeds into
  two groups of the arms' sizes: exact (every split) up to :data:`EXACT_MAX_SPLITS`
  splits, else Monte Carlo over :data:`MC_SPLITS` random splits, ``(1 + hits) / (1 + n)``;
- :func:`prob_improvement`: ``P(a > b) + P(a = b) / 2`` over seed pairs, rliable's
  probability of improvement, with its stratified-bootstrap CI from rliable;
- :func:`holm`: Holm's step-down adjustment of a family of p-values.

:func:`compare_arms` runs them per (env, metric) for each arm against the baseline and
for ``causal`` against ``constant``. An arm with fewer than 2 seeds gets point values
and the note "no test possible".
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from itertools import combinations, islice
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from confounded_envs.benchmark.config import SummaryOptions, order_methods
from confounded_envs.errors import UserError

__all__ = [
    "COMPARED",
    "EXACT_MAX_SPLITS",
    "MC_SPLITS",
    "NO_TEST",
    "Permutation",
    "arm_pairs",
    "bootstrap_diff_ci",
    "compare_arms",
    "holm",
    "n_splits",
    "permutation_test",
    "prob_improvement",
    "welch",
]

# Per-seed metrics compared between arms (columns of ``seed_stats``).
COMPARED = ("auc", "final_window", "best")
EXACT_MAX_SPLITS = 200_000  # C(20, 10) = 184,756: 10 vs 10 seeds is still exact
MC_SPLITS = 200_000
NO_TEST = "no test possible"
_CHUNK = 20_000  # splits scored at once (bounds the index array's memory)


@dataclass(frozen=True)
class Permutation:
    """A permutation test of ``mean(a) - mean(b)``.

    Attributes:
        p_greater: p for "a above b" (share of splits with a difference >= the observed).
        p_less: p for "a below b" (share with a difference <= the observed).
        p_two: two-sided p (share with ``|difference|`` >= the observed's).
        exact: every split was scored (else ``n_splits`` random ones).
        n_splits: the splits scored.
    """

    p_greater: float
    p_less: float
    p_two: float
    exact: bool
    n_splits: int

    def p(self, alternative: str) -> float:
        """The p of ``"greater"``, ``"less"`` or ``"two-sided"``."""
        return {"greater": self.p_greater, "less": self.p_less, "two-sided": self.p_two}[
            alternative
        ]


def n_splits(n_a: int, n_b: int) -> int:
    """The number of splits of ``n_a + n_b`` seeds into groups of ``n_a`` and ``n_b``."""
    return math.comb(n_a + n_b, n_a)


def _splits(n: int, k: int, exact: bool, n_random: int, seed: int) -> Iterator[np.ndarray]:
    """Index arrays ``(splits, k)`` of the first group's members, in chunks."""
    if exact:
        every = combinations(range(n), k)
        while chunk := list(islice(every, _CHUNK)):
            yield np.array(chunk, dtype=np.intp)
        return
    rng = np.random.default_rng(seed)
    for start in range(0, n_random, _CHUNK):
        rows = min(_CHUNK, n_random - start)
        yield rng.permuted(np.tile(np.arange(n), (rows, 1)), axis=1)[:, :k]


def permutation_test(
    a: ArrayLike,
    b: ArrayLike,
    max_exact: int = EXACT_MAX_SPLITS,
    n_random: int = MC_SPLITS,
    seed: int = 0,
) -> Permutation:
    """The permutation test of ``mean(a) - mean(b)`` (see the module docstring).

    Raises:
        UserError: a value is NaN or infinite (every comparison with it is False, which
            would read as p = 0: a false effect).
    """
    a, b = _finite(a, "a"), _finite(b, "b")
    pooled = np.concatenate([a, b])
    n, k, total = len(pooled), len(a), float(pooled.sum())
    exact = n_splits(len(a), len(b)) <= max_exact

    def diff(sum_a: Any) -> Any:  # the same arithmetic for the observed and the splits
        return sum_a / k - (total - sum_a) / (n - k)

    observed = diff(float(a.sum()))
    # Splits that tie the observed difference differ from it only by rounding.
    tol = 1e-9 * (float(np.abs(pooled).max()) + 1.0)
    hi = lo = two = scored = 0
    for idx in _splits(n, k, exact, n_random, seed):
        d = diff(pooled[idx].sum(axis=1))
        hi += int((d >= observed - tol).sum())
        lo += int((d <= observed + tol).sum())
        two += int((np.abs(d) >= abs(observed) - tol).sum())
        scored += len(d)
    if exact:
        return Permutation(hi / scored, lo / scored, two / scored, True, scored)
    # Monte Carlo: the observed split counts as one of the splits (a valid p, never 0).
    mc = [(c + 1) / (scored + 1) for c in (hi, lo, two)]
    return Permutation(mc[0], mc[1], mc[2], False, scored)


def _finite(x: ArrayLike, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    bad = int((~np.isfinite(arr)).sum())
    if bad:
        raise UserError(
            f"permutation test: {bad} of the {arr.size} values of {name} are NaN or infinite; "
            "a seed's metric must be finite (check its eval.csv)"
        )
    return arr


def bootstrap_diff_ci(
    a: ArrayLike,
    b: ArrayLike,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap CI of ``mean(a) - mean(b)``, each arm's seeds resampled
    independently (with replacement, at its own size)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    rng = np.random.default_rng(seed)
    ia = rng.integers(0, len(a), size=(reps, len(a)))
    ib = rng.integers(0, len(b), size=(reps, len(b)))
    diffs = a[ia].mean(axis=1) - b[ib].mean(axis=1)
    tail = (1 - confidence) / 2 * 100
    lo, hi = np.percentile(diffs, [tail, 100 - tail])
    return float(lo), float(hi)


def welch(a: ArrayLike, b: ArrayLike) -> tuple[float, float, float]:
    """Welch's t, its degrees of freedom and two-sided p (NaN when both arms are constant)."""
    from scipy.stats import ttest_ind

    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    # No spread in either arm (up to the rounding of a rolling mean): t is undefined.
    scale = float(np.abs(np.concatenate([a, b])).max()) + 1.0
    if max(np.ptp(a), np.ptp(b)) <= 1e-9 * scale:
        return math.nan, math.nan, math.nan
    with warnings.catch_warnings():
        # scipy warns of a constant arm; one arm without spread still has a Welch t.
        warnings.filterwarnings("ignore", message="Precision loss occurred")
        res = ttest_ind(a, b, equal_var=False)
    return float(res.statistic), float(res.df), float(res.pvalue)


def _poi(a: np.ndarray, b: np.ndarray) -> float:
    """``P(a > b) + P(a = b) / 2`` over all seed pairs (the Mann-Whitney U / (n_a n_b))."""
    a, b = np.asarray(a).reshape(-1, 1), np.asarray(b).reshape(1, -1)
    return float(((a > b).sum() + 0.5 * (a == b).sum()) / (a.size * b.size))


def prob_improvement(
    a: ArrayLike,
    b: ArrayLike,
    ci: bool = True,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """rliable's probability of improvement of ``a`` over ``b`` and its CI (NaN without ``ci``).

    Raises:
        ImportError: ``ci`` without rliable (the message says how to install it or to
            pass ``--no-ci``).
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    point = _poi(a, b)
    if not ci:
        return point, math.nan, math.nan
    from confounded_envs.benchmark.stats import rliable_interval

    # rliable's bootstrap of its metric, with the metric counted by _poi: the same
    # number as rliable.metrics.probability_of_improvement on one task, without a
    # scipy Mann-Whitney call per resample (13x faster at 2000 reps).
    cis = rliable_interval((a[:, None], b[:, None]), _poi, reps, confidence, seed)
    lo, hi = cis.ravel()
    return point, float(lo), float(hi)


def holm(pvalues: ArrayLike) -> np.ndarray:
    """Holm's step-down adjusted p-values, in the given order (NaN stays NaN, not counted).

    The j-th smallest of m p-values becomes ``max over i <= j of min(1, (m - i + 1) p_(i))``:
    reject where the adjusted p <= alpha, and the family-wise error stays <= alpha.
    """
    p = np.asarray(pvalues, dtype=np.float64)
    out = np.full(p.shape, np.nan)
    valid = np.flatnonzero(np.isfinite(p))
    m = len(valid)
    order = valid[np.argsort(p[valid], kind="stable")]
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out


def arm_pairs(methods: Sequence[str], baseline: str) -> list[tuple[str, str]]:
    """(arm, against) pairs: every arm against ``baseline``, then ``causal`` against
    ``constant`` (the alive-bonus control) when both are there."""
    present = order_methods(methods)
    pairs = [(m, baseline) for m in present if m != baseline] if baseline in present else []
    if "causal" in present and "constant" in present:
        pairs.append(("causal", "constant"))
    return pairs


def _compare(a: np.ndarray, b: np.ndarray, opts: SummaryOptions) -> dict[str, Any]:
    """One row of the comparisons table (point values only below 2 seeds an arm)."""
    row: dict[str, Any] = {
        "n_a": len(a),
        "n_b": len(b),
        "mean_a": float(a.mean()),
        "mean_b": float(b.mean()),
        "diff": float(a.mean() - b.mean()),
        "poi": _poi(a, b),
        "note": "",
    }
    if min(len(a), len(b)) < 2:
        return {**row, "note": NO_TEST}
    lo, hi = bootstrap_diff_ci(a, b, opts.reps, opts.confidence, opts.seed)
    t, df, p_welch = welch(a, b)
    perm = permutation_test(a, b, seed=opts.seed)
    _, poi_lo, poi_hi = prob_improvement(a, b, opts.ci, opts.reps, opts.confidence, opts.seed)
    return {
        **row,
        **{"diff_lo": lo, "diff_hi": hi, "welch_t": t, "welch_df": df, "welch_p": p_welch},
        **{"perm_p_greater": perm.p_greater, "perm_p_less": perm.p_less},
        **{"perm_p_two": perm.p_two, "perm_exact": perm.exact, "perm_splits": perm.n_splits},
        **{"poi_lo": poi_lo, "poi_hi": poi_hi},
    }


def compare_arms(
    per_seed: pd.DataFrame, opts: SummaryOptions, metrics: Sequence[str] = COMPARED
) -> pd.DataFrame:
    """Every arm against ``opts.baseline`` and ``causal`` against ``constant``, per
    (env, metric), with Holm's adjustment of the two-sided permutation p over the
    comparisons of one (env, metric) (column ``holm_p``).

    Columns: env, metric, arm, vs, n_a, n_b, mean_a, mean_b, diff, diff_lo, diff_hi,
    welch_t, welch_df, welch_p, perm_p_greater, perm_p_less, perm_p_two, perm_exact,
    perm_splits, poi, poi_lo, poi_hi, holm_p, note.
    """
    rows = []
    for env, g in per_seed.groupby("env", sort=True):
        for metric in (m for m in metrics if m in g):
            family = []
            for arm, vs in arm_pairs(g["method"].unique(), opts.baseline):
                a = g.loc[g["method"] == arm, metric].to_numpy(dtype=np.float64)
                b = g.loc[g["method"] == vs, metric].to_numpy(dtype=np.float64)
                family.append({"env": env, "metric": metric, "arm": arm, "vs": vs})
                family[-1].update(_compare(a, b, opts))
            adjusted = holm([r.get("perm_p_two", math.nan) for r in family])
            rows += [{**r, "holm_p": p} for r, p in zip(family, adjusted, strict=True)]
    return pd.DataFrame(rows)
