"""What sets the causal fit's p (benchmarks/propensity_mechanism.py): known behaviour."""

from __future__ import annotations

import importlib.util
from dataclasses import replace
from pathlib import Path

import numpy as np

from potentials.causal import CausalConfig

_spec = importlib.util.spec_from_file_location(
    "propensity_mechanism",
    Path(__file__).resolve().parents[2] / "benchmarks" / "propensity_mechanism.py",
)
assert _spec and _spec.loader
mech = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(mech)

PAPER = CausalConfig()
FREE = replace(PAPER, log_density_max=50.0, min_action_gap=0.0)


def test_without_clamp_and_push_p_does_not_depend_on_the_spread():
    """log pi(x) - log pi(x_k) = -(|e|^2 - |e_k|^2) / 2: sigma cancels (tanh aside)."""
    medians = [np.median(mech.p_of(s, FREE, 4000)) for s in (0.02, 0.05, 0.1)]
    assert max(medians) - min(medians) < 0.01
    assert abs(np.mean(medians) - mech.unclamped_median()) < 0.01
    assert 0.56 < mech.unclamped_median() < 0.59  # sigmoid((3 - median chi2_3) / 2) ~ 0.58


def test_the_upper_clamp_makes_p_one_half_for_a_narrow_policy():
    """Density above exp(-0.01) for the taken action and every alternative: p = 0.5."""
    p = mech.p_of(0.1, PAPER, 4000)
    assert np.mean(np.isclose(p, 0.5, atol=1e-6)) > 0.1
    lifted = mech.p_of(0.1, replace(PAPER, log_density_max=50.0), 4000)
    assert not np.isclose(lifted, 0.5, atol=1e-6).any()


def test_the_push_sends_p_to_one_when_the_spread_is_below_the_gap():
    """Every alternative pushed 0.1 from the taken action is far in the tails of a
    sigma = 0.02 policy: p ~ 1, the data's branch alone."""
    assert np.mean(mech.p_of(0.02, PAPER, 2000) > 0.99) > 0.99
    assert np.median(mech.p_of(0.02, replace(PAPER, min_action_gap=0.0), 2000)) < 0.7


def test_the_causal_target_falls_as_p_rises_so_a_larger_p_than_theorem_1s_is_tighter():
    """y <= b and V_not >= V'(s') (the max over the alternatives includes it), so the
    target p (y + g V') + (1 - p) (b + g V_not) can only fall as p rises: a weight above
    Theorem 1's P(x|s) gives a value below the theorem's bound, outside its guarantee."""
    import torch

    from potentials.causal import _target

    gen = torch.Generator().manual_seed(0)
    bsz, k, d = 64, 5, 3
    s_alt, s_next = torch.randn(bsz, k, d, generator=gen), torch.randn(bsz, d, generator=gen)
    b = 1.0
    y = b - torch.rand(bsz, generator=gen)  # every reward at most b

    def twin(rows, dtype=None):  # a fixed "value" of each row, the same for both twins
        v = rows.sum(-1) * 3.0
        return torch.stack([v, v])

    done = torch.zeros(bsz)
    targets = [
        _target(twin, torch.full((bsz,), p), s_alt, s_next, y, done, b, -1e9, 1e9, PAPER)
        for p in (0.0, 0.02, 0.14, 0.5, 0.9, 1.0)
    ]
    for lo, hi in zip(targets, targets[1:], strict=False):
        assert (hi <= lo + 1e-5).all()
    assert (targets[0] - targets[-1]).min() >= 0 and (targets[0] - targets[-1]).max() > 0
