"""How much a potential says beyond its ceiling: tightness, spread, rank correlation, verdict.

An upper bound near its ceiling ``b / (1 - gamma)`` everywhere passes the soundness check
("potential >= return-to-go") almost by construction and carries little information. On a
checkpoint's data (states with their discounted return-to-go ``G``) this measures:

- **tightness** ``(phi - G) / (ceiling - G)``, averaged over states: 0 when the potential
  is the return-to-go, 1 when it is the ceiling (negative below the return-to-go);
- **spread** ``std(phi) / ceiling`` on the states at least :data:`AWAY_STEPS` steps from a
  termination (a potential flat away from falls ranks nothing there);
- **Spearman** ``rho(phi, G)`` over all states and over those away from falls (near a fall
  the return-to-go drops and even a crude potential follows it).

:func:`verdict` turns the last two into *informative*, *weak* or *near-trivial* under the
thresholds below. :func:`propensity_record` summarises a causal fit's ``p`` (the taken
action's relative density) for the checkpoint's metadata. Everything here is numpy only.

Example:
    >>> import numpy as np
    >>> g = np.array([0.0, 1.0, 2.0, 3.0])
    >>> info = informativeness(g + 1.0, g, ceiling=5.0, steps_to_termination=np.full(4, np.inf))
    >>> round(info.tightness, 3), info.spearman, verdict(info.spearman_away, info.tightness)
    (0.321, 1.0, 'informative')
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

__all__ = [
    "AWAY_STEPS",
    "INFORMATIVE_SPEARMAN",
    "INFORMATIVE_TIGHTNESS",
    "TRIVIAL_SPEARMAN",
    "TRIVIAL_TIGHTNESS",
    "P_QUANTILES",
    "Verdict",
    "Informativeness",
    "spearman",
    "away_from_falls",
    "informativeness",
    "verdict",
    "propensity_record",
]

# The rule of issue 21, in one place.
AWAY_STEPS = 20
"""a state is "away from falls" when at least this many steps separate it from a termination"""
INFORMATIVE_SPEARMAN = 0.3
"""informative: Spearman away from falls at least this ..."""
INFORMATIVE_TIGHTNESS = 0.7
"""... and mean tightness at most this"""
TRIVIAL_SPEARMAN = 0.1
"""near-trivial: Spearman away from falls below this (or undefined: a constant potential) ..."""
TRIVIAL_TIGHTNESS = 0.9
"""... or mean tightness above this"""
P_QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)
"""the quantiles of p a causal fit records"""

Verdict = Literal["informative", "weak", "near-trivial"]


@dataclass(frozen=True)
class Informativeness:
    """The statistics of one potential on one set of states.

    ``tightness`` and ``spread`` are None without a ceiling (a potential that is not a
    value, such as T-REX's learned reward); a Spearman correlation is NaN when either
    side is constant or fewer than two states are there.
    """

    tightness: float | None
    """mean of (phi - G) / (ceiling - G) over all states"""
    spread: float | None
    """std(phi) / ceiling over the states away from falls"""
    spearman: float
    """Spearman(phi, G) over all states"""
    spearman_away: float
    """Spearman(phi, G) over the states away from falls"""
    n_states: int
    n_away: int


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman's rank correlation (average ranks for ties); NaN if either side is constant."""
    from scipy.stats import rankdata

    if len(a) < 2:
        return float("nan")
    ra, rb = rankdata(a), rankdata(b)
    if ra.std() == 0 or rb.std() == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])


def away_from_falls(steps_to_termination: np.ndarray, steps: int = AWAY_STEPS) -> np.ndarray:
    """States with at least ``steps`` steps to a termination (``inf``: none follows)."""
    return np.asarray(steps_to_termination, dtype=np.float64) >= steps


def informativeness(
    phi: np.ndarray,
    rtg: np.ndarray,
    ceiling: float | None,
    steps_to_termination: np.ndarray,
) -> Informativeness:
    """The statistics of potential ``phi`` against the return-to-go ``rtg``, per state.

    Args:
        phi: (N,) the potential on the states, in the units of ``rtg``.
        rtg: (N,) the discounted return-to-go of each state.
        ceiling: the largest value a state can have, ``b / (1 - gamma)``; None for none.
        steps_to_termination: (N,) steps from each state to its episode's termination
            (1 at the step that terminates; ``inf`` when the episode was not terminated).
    """
    phi, rtg = np.asarray(phi, dtype=np.float64), np.asarray(rtg, dtype=np.float64)
    if phi.shape != rtg.shape or phi.shape != np.shape(steps_to_termination) or phi.ndim != 1:
        raise ValueError(
            f"phi {phi.shape}, rtg {rtg.shape} and steps_to_termination "
            f"{np.shape(steps_to_termination)} must be the same (N,) shape"
        )
    away = away_from_falls(steps_to_termination)
    tight = spread = None
    if ceiling is not None:
        room = ceiling - rtg
        # NOTE: the ceiling is above every return-to-go of the data; a state at it (room 0)
        # says nothing either way and is left out rather than divided by zero.
        ok = room > 0
        tight = float(np.mean((phi[ok] - rtg[ok]) / room[ok])) if ok.any() else float("nan")
        spread = float(phi[away].std() / ceiling) if away.any() else float("nan")
    return Informativeness(
        tightness=tight,
        spread=spread,
        spearman=spearman(phi, rtg),
        spearman_away=spearman(phi[away], rtg[away]),
        n_states=len(phi),
        n_away=int(away.sum()),
    )


def verdict(spearman_away: float, tightness: float) -> Verdict:
    """*informative*, *weak* or *near-trivial* under the thresholds above.

    An undefined (NaN) correlation, a constant potential's, counts as below every threshold.

    >>> verdict(0.3, 0.7), verdict(0.29, 0.7), verdict(0.5, 0.91), verdict(0.09, 0.2)
    ('informative', 'weak', 'near-trivial', 'near-trivial')
    """
    rho = -np.inf if np.isnan(spearman_away) else spearman_away
    if rho >= INFORMATIVE_SPEARMAN and tightness <= INFORMATIVE_TIGHTNESS:
        return "informative"
    if rho < TRIVIAL_SPEARMAN or tightness > TRIVIAL_TIGHTNESS:
        return "near-trivial"
    return "weak"


def propensity_record(
    p: np.ndarray, clamp_hits: dict[str, int], n_taken: int, n_alternatives: int
) -> dict[str, Any]:
    """The JSON summary of a causal fit's ``p`` that its checkpoint keeps.

    Args:
        p: (N,) the taken action's relative density, one per state.
        clamp_hits: how many log densities sat at each clamp: ``taken_at_min``,
            ``taken_at_max``, ``alternatives_at_min``, ``alternatives_at_max``.
        n_taken: the taken actions' log densities counted (N).
        n_alternatives: the alternatives' log densities counted (N * K).
    """
    p = np.asarray(p, dtype=np.float64)
    if not len(p):
        raise ValueError("propensity_record needs at least one p")
    qs = np.quantile(p, P_QUANTILES)
    shares = {
        k: v / max(1, n_taken if k.startswith("taken") else n_alternatives)
        for k, v in clamp_hits.items()
    }
    return {
        "quantiles": {f"{q:g}": float(v) for q, v in zip(P_QUANTILES, qs, strict=True)},
        "mean": float(p.mean()),
        "share_at_clamp": {k: float(v) for k, v in shares.items()},
        "n_states": len(p),
    }
