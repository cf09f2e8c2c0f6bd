"""The comparison statistics of ``summarize``, against answers worked out by hand."""

from __future__ import annotations

import math
import sys

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from confounded_envs.benchmark import ResultWriter
from confounded_envs.benchmark.compare import (
    NO_TEST,
    bootstrap_diff_ci,
    holm,
    permutation_test,
    prob_improvement,
    welch,
)
from confounded_envs.benchmark.plots import profile_shares
from confounded_envs.benchmark.stats import curve_best, final_window, seed_stats
from confounded_envs.benchmark.summarize import SummaryOptions, load_evals, summarize
from confounded_envs.errors import UserError

HOP = "ConfoundedHopper-v5-mask2"


def _write(root, env, method, seed, returns, every=100):
    w = ResultWriter(root, env, method, seed)
    for i, r in enumerate(returns, start=1):
        w.write_eval(i * every, [r, r])


# -- per-seed metrics -------------------------------------------------------------------
def test_final_window_is_the_mean_of_the_last_ceil_ten_percent():
    assert final_window(np.arange(1.0, 31.0)) == 29.0  # 30 evals: the last 3 (28, 29, 30)
    assert final_window(np.arange(1.0, 26.0)) == 24.0  # 25 evals: ceil(2.5) = 3 (23, 24, 25)
    assert final_window(np.arange(1.0, 12.0)) == 10.5  # 11 evals: ceil(1.1) = 2 (10, 11)
    assert final_window(np.array([4.0, 7.0])) == 7.0  # at least one


def test_auc_final_window_and_the_two_readings_of_best(tmp_path):
    # Seed 0 peaks at step 200, seed 1 at step 300: each seed's max is 10, but the
    # seed-mean curve (0, 5, 5, 0) never passes 5.
    _write(tmp_path, HOP, "none", 0, [0.0, 10.0, 0.0, 0.0])
    _write(tmp_path, HOP, "none", 1, [0.0, 0.0, 10.0, 0.0])
    evals = load_evals(tmp_path)
    st = seed_stats(evals, window=1).set_index("seed")
    assert st.at[0, "auc"] == 2.5 and st.at[1, "auc"] == 2.5
    assert st.at[0, "final_window"] == 0.0  # ceil(0.4) = 1: the last evaluation
    assert st["best"].mean() == 10.0
    paper = curve_best(evals, window=1).iloc[0]
    assert (paper["curve_best"], paper["curve_best_steps"]) == (5.0, 200)
    # Window 2: the seed-mean curve's rolling means are 2.5, 5, 2.5 -> 5, ending at 300.
    paper2 = curve_best(evals, window=2).iloc[0]
    assert (paper2["curve_best"], paper2["curve_best_steps"]) == (5.0, 300)


# -- the tests --------------------------------------------------------------------------
def test_permutation_p_of_two_against_two_seeds_enumerated_by_hand():
    # Pooled 3, 5, 1, 2 (sum 11): a split's difference is sum(group a) - 5.5. The six
    # group-a sums 8, 4, 5, 6, 7, 3 give 2.5, -1.5, -0.5, 0.5, 1.5, -2.5; observed 2.5.
    perm = permutation_test([3.0, 5.0], [1.0, 2.0])
    assert perm.exact and perm.n_splits == 6
    assert perm.p_greater == pytest.approx(1 / 6)
    assert perm.p_less == pytest.approx(1.0)
    assert perm.p_two == pytest.approx(2 / 6)  # |d| >= 2.5: the observed and its mirror


def test_permutation_counts_ties_with_the_observed_split():
    # Pooled 1, 2, 1, 2: differences sum(a) - 3 over the splits are 0, -1, 0, 0, 1, 0.
    perm = permutation_test([1.0, 2.0], [1.0, 2.0])
    assert (perm.p_greater, perm.p_less, perm.p_two) == pytest.approx((5 / 6, 5 / 6, 1.0))


def test_permutation_beyond_the_exact_limit_is_monte_carlo():
    mc = permutation_test([3.0, 5.0], [1.0, 2.0], max_exact=5, n_random=30_000, seed=1)
    assert not mc.exact and mc.n_splits == 30_000
    assert mc.p_greater == pytest.approx(1 / 6, abs=0.01)
    assert mc.p_two == pytest.approx(1 / 3, abs=0.01)
    # Unequal arms: 3 vs 2 seeds, 10 splits; observed is the largest of them.
    exact = permutation_test([5.0, 6.0, 7.0], [1.0, 2.0])
    assert exact.n_splits == 10 and exact.p_greater == pytest.approx(0.1)
    # (1 + hits) / (1 + n): never 0, even when no random split reaches the observed.
    far = permutation_test(np.arange(20.0) + 100, np.arange(20.0), n_random=1000)
    assert far.p_greater == pytest.approx(1 / 1001)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_non_finite_metric_is_refused_not_read_as_p_zero(bad):
    # NaN compares False with everything: counted, it would give p = 0, a false effect.
    with pytest.raises(UserError, match=r"1 of the 3 values of b are NaN or infinite"):
        permutation_test([1.0, 2.0, 3.0], [1.0, bad, 2.0])


def test_welch_against_the_hand_formula():
    a, b = np.array([1.0, 2.0, 3.0, 4.0]), np.array([2.0, 4.0, 6.0, 8.0, 10.0])
    va, vb = 5 / 3, 10.0  # sample variances (ddof=1)
    se2 = va / 4 + vb / 5
    t_hand = (2.5 - 6.0) / math.sqrt(se2)
    df_hand = se2**2 / ((va / 4) ** 2 / 3 + (vb / 5) ** 2 / 4)
    t, df, p = welch(a, b)
    assert t == pytest.approx(t_hand) and t == pytest.approx(-2.2515, abs=1e-4)
    assert df == pytest.approx(df_hand) and df == pytest.approx(5.5208, abs=1e-4)
    assert p == pytest.approx(2 * sps.t.sf(abs(t_hand), df_hand))
    assert all(math.isnan(x) for x in welch([5.0, 5.0], [3.0, 3.0]))  # no spread anywhere


def test_bootstrap_ci_resamples_each_arm_on_its_own():
    assert bootstrap_diff_ci([5.0, 5.0, 5.0], [2.0, 2.0]) == (3.0, 3.0)
    # a = (0, 10), b = (0, 10): a resampled mean is 0, 5, 10 w.p. 1/4, 1/2, 1/4, so the
    # difference is -10 w.p. 1/16 > 2.5%: the 95% interval is [-10, 10].
    assert bootstrap_diff_ci([0.0, 10.0], [0.0, 10.0], reps=4000) == (-10.0, 10.0)
    lo, hi = bootstrap_diff_ci([0.0, 10.0], [0.0, 10.0], reps=4000, confidence=0.5)
    assert (lo, hi) == (-5.0, 5.0)  # P(|d| <= 5) = 14/16: the quartiles are -5 and 5


def test_probability_of_improvement_matches_rliable():
    from rliable import metrics

    a, b = np.array([3.0, 4.0, 1.0]), np.array([1.0, 2.0, 2.0])
    # 3 and 4 beat all three; 1 ties one 1 (half) and loses twice: 6.5 / 9.
    point, lo, hi = prob_improvement(a, b, reps=500)
    assert point == pytest.approx(6.5 / 9)
    assert point == pytest.approx(metrics.probability_of_improvement(a[:, None], b[:, None]))
    assert 0 <= lo <= point <= hi <= 1
    no_ci = prob_improvement(a, b, ci=False)
    assert no_ci[0] == pytest.approx(6.5 / 9) and math.isnan(no_ci[1])


def test_probability_of_improvement_ci_is_its_bootstrap_worked_out():
    # a = (0, 10) against b = (5, 5): a resample of a is (0, 0), a mixed pair or (10, 10)
    # with chances 1/4, 1/2, 1/4, giving P(a > b) = 0, 1/2, 1: the 95% interval spans
    # [0, 1] and the middle 40% (the 30% and 70% quantiles) is 1/2.
    a, b = [0.0, 10.0], [5.0, 5.0]
    assert prob_improvement(a, b, reps=2000)[1:] == (0.0, 1.0)
    assert prob_improvement(a, b, reps=2000, confidence=0.4)[1:] == (0.5, 0.5)


def test_probability_of_improvement_ci_needs_rliable(monkeypatch):
    monkeypatch.setitem(sys.modules, "rliable", None)
    with pytest.raises(ImportError, match="--no-ci"):
        prob_improvement([1.0, 2.0], [0.0, 1.0])


def test_holm_on_three_known_p_values():
    # Sorted 0.01, 0.03, 0.04: 3 x 0.01 = 0.03; 2 x 0.03 = 0.06; max(0.06, 1 x 0.04) = 0.06.
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([0.6, 0.7]) == pytest.approx([1.0, 1.0])  # 2 x 0.6, clipped at 1
    adjusted = holm([0.02, math.nan, 0.5])  # NaN (no test) is not one of the family
    assert adjusted[0] == pytest.approx(0.04) and adjusted[2] == pytest.approx(0.5)
    assert math.isnan(adjusted[1])


def test_profile_shares_are_the_fraction_of_runs_above_tau():
    assert profile_shares(np.array([1.0, 2.0, 3.0, 4.0]), np.array([0.0, 2.0, 4.0])) == (
        pytest.approx([1.0, 0.5, 0.0])
    )


# -- summarize ---------------------------------------------------------------------------
@pytest.fixture
def arms(tmp_path):
    """Constant runs, so every per-seed metric is the run's constant:
    none 10, 20; causal 30, 50; constant 20, 40; full (one seed) 100."""
    for method, values in {"none": [10, 20], "causal": [30, 50], "constant": [20, 40]}.items():
        for seed, v in enumerate(values):
            _write(tmp_path, HOP, method, seed, [float(v)] * 4)
    _write(tmp_path, "Hopper-v5", "full", 0, [100.0] * 4)
    return tmp_path


def test_summarize_compares_every_arm_with_none_and_causal_with_constant(arms):
    s = summarize(arms, opts=SummaryOptions(reps=300), plots=False)
    c = s.comparisons[s.comparisons["metric"] == "auc"].set_index(["arm", "vs"])
    # METHOD_ORDER: full, none, ..., the controls, causal; then causal against constant.
    assert list(c.index) == [("full", "none"), ("constant", "none"), ("causal", "none"),
                             ("causal", "constant")]  # fmt: skip
    cn = c.loc[("causal", "none")]
    # Pooled 30, 50, 10, 20: differences sum(a) - 55 are 25, -15, -5, 5, 15, -25.
    assert cn["diff"] == 25.0
    assert (cn["perm_p_greater"], cn["perm_p_two"]) == pytest.approx((1 / 6, 2 / 6))
    # Welch: variances 200 and 50, se^2 = 125, df = 125^2 / (100^2 + 25^2).
    assert cn["welch_t"] == pytest.approx(25 / math.sqrt(125))
    assert cn["welch_df"] == pytest.approx(125**2 / (100**2 + 25**2))
    assert cn["poi"] == 1.0
    # Pooled 20, 40, 10, 20: differences sum(a) - 45 are 15, -15, -5, 5, 15, -15.
    assert c.loc[("constant", "none"), "perm_p_two"] == pytest.approx(4 / 6)
    assert c.loc[("causal", "constant"), "diff"] == 10.0
    # One full seed: point values only.
    full = c.loc[("full", "none")]
    assert full["note"] == NO_TEST and full["diff"] == 85.0 and np.isnan(full["perm_p_two"])
    # Holm over the three tests: 3 x 1/3 = 1, and the others at least that.
    assert c["holm_p"].dropna().tolist() == pytest.approx([1.0, 1.0, 1.0])
    md = s.markdown
    assert "| Full State SAC − SAC Baseline | 1 vs 2 | 85.0 | no test possible |" in md
    assert "| Causal PBRS − SAC Baseline | 2 vs 2 | 25.0 [" in md and "(exact)" in md
    assert "mean ± std over seeds (the sample std, ddof=1)" in md
    assert "## AUC (mean evaluation return up to the budget)" in md
    assert pd.read_csv(arms / "comparisons.csv").shape[0] == len(s.comparisons)


def test_summarize_draws_a_performance_profile_per_env(arms):
    s = summarize(arms, opts=SummaryOptions(ci=False), plots=True)
    assert arms / f"profile_{HOP}.png" in s.files and (arms / f"profile_{HOP}.png").is_file()
    # Without rliable (--no-ci), the comparisons keep their point values and tests.
    cn = s.comparisons.set_index(["metric", "arm", "vs"]).loc[("best", "causal", "none")]
    assert cn["poi"] == 1.0 and np.isnan(cn["poi_lo"]) and cn["perm_p_greater"] == 1 / 6
