"""benchmarks/power_analysis.py: the power figures behind the plans' seed counts."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from confounded_envs.benchmark.sequential import nominal_level, spending_boundaries

_spec = importlib.util.spec_from_file_location(
    "power_analysis", Path(__file__).parents[1] / "benchmarks" / "power_analysis.py"
)
assert _spec and _spec.loader
power = importlib.util.module_from_spec(_spec)
sys.modules["power_analysis"] = power
_spec.loader.exec_module(power)

SIMS = 20_000  # a simulated rate's SE is at most 0.0035


def _t_power(d: float, n: int, alpha: float = 0.05) -> float:
    """One-sided two-sample t power, from the noncentral t (equal variances, n a side)."""
    df, nc = 2 * n - 2, d * math.sqrt(n / 2)
    return float(stats.nct.sf(stats.t.isf(alpha, df), df, nc))


def test_the_design_keeps_its_level():
    r = power.simulate(0.0, [10, 20], 0.05, SIMS)
    assert r["power"] == pytest.approx(0.05, abs=0.01)  # the type I error of both looks
    # One look alone at the full level rejects as often as its test's level says.
    assert r["single"][20] == pytest.approx(0.05, abs=0.01)


@pytest.mark.parametrize("d, n", [(0.5, 20), (0.76, 10), (0.76, 20), (1.0, 10)])
def test_single_looks_match_the_noncentral_t(d, n):
    # Welch's t against Student's closed form: equal variances, so they differ by little.
    r = power.simulate(d, [10, 20], 0.05, SIMS)
    assert r["single"][n] == pytest.approx(_t_power(d, n), abs=0.015)


def test_the_sequential_design_adds_up():
    r = power.simulate(0.76, [10, 20], 0.05, SIMS)
    np.testing.assert_allclose(r["boundaries"], spending_boundaries([0.5, 1.0], 0.05))
    np.testing.assert_allclose(r["levels"], nominal_level(r["boundaries"]))
    assert sum(r["stop_share"]) == pytest.approx(1.0)
    assert r["expected_seeds"] == pytest.approx(10 * r["stop_share"][0] + 20 * r["stop_share"][1])
    # O'Brien-Fleming spends almost nothing at the first look: the design's power is
    # within a point of one look at 20 seeds (0.760 against 0.762 here), far above one
    # look at 10.
    assert abs(r["power"] - r["single"][20]) < 0.01 and r["power"] > r["single"][10] + 0.2


def test_power_grows_with_the_effect_and_futility_stops_the_wrong_way():
    powers = [power.simulate(d, [10, 20], 0.05, SIMS)["power"] for d in (0.0, 0.33, 0.76, 1.0)]
    assert powers == sorted(powers) and powers[-1] > 0.8
    worse = power.simulate(-1.0, [10, 20], 0.05, SIMS)
    assert worse["power"] < 0.001
    # Futility at look 1: the t statistic (n = 10 a side, df 18, noncentrality -sqrt(5))
    # below the t quantile of the first boundary's level. Welch's df is at most 18, so
    # its tails are a little heavier and it stops a little less often.
    c1 = spending_boundaries([0.5, 1.0], 0.05)[0]
    t1 = stats.t.isf(stats.norm.sf(c1), 18)
    expected = stats.nct.cdf(-t1, 18, -math.sqrt(5))
    assert expected - 0.025 < worse["stop_share"][0] <= expected + 0.01


def test_the_command_prints_each_effect_and_the_level(capsys):
    assert power.main(["--d", "0.5", "--sims", "2000"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("looks at [10, 20] seeds/arm, one-sided alpha 0.05, 2000")
    assert out[1].startswith("d=0.50: sequential power")
    assert out[2].startswith("d=0 (type I error of the design):")
