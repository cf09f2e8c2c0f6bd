"""O'Brien-Fleming boundaries: against published values and against scipy's multivariate
normal, which computes the crossing probabilities another way."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal, norm

from confounded_envs.benchmark.sequential import (
    boundaries,
    classic_obf_boundaries,
    crossing_probabilities,
    nominal_level,
    obf_spending,
    spending_boundaries,
)


def _no_crossing(c, t, sides):
    """P(no look crosses) from the joint normal of (Z_1..Z_K), corr sqrt(t_i / t_j)."""
    t = np.asarray(t)
    cov = np.sqrt(np.minimum.outer(t, t) / np.maximum.outer(t, t))
    lower = -np.asarray(c) if sides == 2 else np.full(len(t), -np.inf)
    mvn = multivariate_normal(mean=np.zeros(len(t)), cov=cov, abseps=1e-8, releps=1e-8)
    return mvn.cdf(np.asarray(c), lower_limit=lower)


def test_two_equal_looks_at_one_sided_0025():
    # O'Brien and Fleming's own boundaries: C = 1.977, c_1 = C sqrt(2) = 2.797.
    assert classic_obf_boundaries([0.5, 1.0], 0.025) == pytest.approx([2.797, 1.977], abs=1e-3)
    # Lan-DeMets spending spends less at the first look: 2.963 and 1.969 (e.g. gsDesign's
    # sfLDOF with K = 2).
    assert spending_boundaries([0.5, 1.0], 0.025) == pytest.approx([2.963, 1.969], abs=1e-3)


def test_the_spending_function():
    # alpha(1) = alpha; alpha(0.5) = 2 - 2 Phi(z_0.9875 / sqrt(0.5)) = 0.001525.
    assert obf_spending(1.0, 0.025) == pytest.approx(0.025)
    z = norm.ppf(1 - 0.025 / 2)  # 2.2414
    assert obf_spending(0.5, 0.025) == pytest.approx(2 - 2 * norm.cdf(z * np.sqrt(2)))
    assert obf_spending(0.5, 0.025) == pytest.approx(0.001525, abs=1e-6)


@pytest.mark.parametrize(
    "t, alpha, sides",
    [
        ([0.5, 1.0], 0.025, 1),
        ([1 / 3, 2 / 3, 1.0], 0.025, 1),
        ([0.3, 0.7, 1.0], 0.05, 1),
        ([0.5, 1.0], 0.05, 2),
        ([0.25, 0.5, 0.75, 1.0], 0.05, 2),
    ],
)
def test_spending_boundaries_spend_the_function_at_every_look(t, alpha, sides):
    c = spending_boundaries(t, alpha, sides)
    for k in range(1, len(t) + 1):
        spent = 1 - _no_crossing(c[:k], t[:k], sides)
        assert spent == pytest.approx(obf_spending(t[k - 1], alpha), abs=2e-6)


@pytest.mark.parametrize("t, sides", [([1 / 3, 2 / 3, 1.0], 1), ([0.5, 1.0], 2)])
def test_classic_boundaries_have_the_total_level(t, sides):
    c = classic_obf_boundaries(t, 0.05, sides)
    assert c * np.sqrt(t) == pytest.approx(np.full(len(t), c[-1]))  # c_k sqrt(t_k) is constant
    assert 1 - _no_crossing(c, t, sides) == pytest.approx(0.05, abs=2e-6)


def test_crossing_probabilities_against_the_multivariate_normal():
    c, t = [2.5, 2.2, 2.0], [0.4, 0.8, 1.0]
    first = crossing_probabilities(c, t)
    cumulative = [1 - _no_crossing(c[:k], t[:k], 1) for k in (1, 2, 3)]
    assert np.cumsum(first) == pytest.approx(cumulative, abs=2e-6)


def test_one_look_is_the_fixed_sample_test_and_levels_convert_back():
    assert spending_boundaries([1.0], 0.05) == pytest.approx([norm.ppf(0.95)])
    assert boundaries("obrien-fleming", [1.0], 0.05, sides=2) == pytest.approx([norm.ppf(0.975)])
    assert nominal_level(1.959964, sides=2) == pytest.approx(0.05, abs=1e-6)
    assert nominal_level(spending_boundaries([0.5, 1.0], 0.025))[0] == pytest.approx(
        norm.sf(2.9626), abs=1e-5
    )


def test_bad_information_fractions_are_refused():
    with pytest.raises(ValueError, match="must increase"):
        spending_boundaries([0.5, 0.5, 1.0], 0.025)
    with pytest.raises(ValueError, match="<= 1"):
        spending_boundaries([0.5, 1.5], 0.025)
    with pytest.raises(ValueError, match="unknown boundaries"):
        boundaries("pocock", [1.0], 0.05)
