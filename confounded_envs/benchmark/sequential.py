"""Group-sequential boundaries: O'Brien-Fleming z boundaries for K looks at a comparison.

At look k the information fraction is ``t_k`` (``0 < t_1 < ... < t_K = 1``) and the
standardised statistic is ``Z_k``; under the null ``(Z_1, ..., Z_K)`` is normal with
``corr(Z_i, Z_j) = sqrt(t_i / t_j)`` (``i <= j``), i.e. ``Z_k = B(t_k) / sqrt(t_k)`` for a
Brownian motion ``B``. A look rejects when ``Z_k >= c_k`` (one-sided) or
``|Z_k| >= c_k`` (two-sided).

- :func:`obf_spending`: the Lan-DeMets O'Brien-Fleming alpha spending function
  ``alpha(t) = 2 - 2 Phi(z_{1 - alpha/2} / sqrt(t))``, for a one-sided level (spent on
  ``Z >= c``) or a two-sided one (spent on ``|Z| >= c``): the same formula, since
  ``alpha(1) = alpha`` either way;
- :func:`spending_boundaries`: the boundaries that spend ``alpha(t_k) - alpha(t_{k-1})``
  at look k (the default of a plan);
- :func:`classic_obf_boundaries`: O'Brien and Fleming's own ``c_k = C / sqrt(t_k)``, with
  one ``C`` for a total level alpha (2.797 and 1.977 for two equal looks at one-sided
  0.025; the spending version gives 2.963 and 1.969 there);
- :func:`crossing_probabilities`: the null probability of first crossing at each look,
  by numerical integration of ``B`` over the continuation region (the recursion of
  Armitage, McPherson and Rowe, 1969), which both of the above solve against;
- :func:`nominal_level`: a boundary as the p-value a look's test must reach.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import brentq
from scipy.stats import norm

__all__ = [
    "BOUNDARIES",
    "boundaries",
    "classic_obf_boundaries",
    "crossing_probabilities",
    "nominal_level",
    "obf_spending",
    "spending_boundaries",
]

BOUNDARIES = ("obrien-fleming", "obrien-fleming-classic")
_GRID = 401  # points over the continuation region of B(t_k): boundaries to ~1e-7
_TAIL = 10.0  # a one-sided region's lower end, in sds of B(t_k): mass below ~1e-23


def _check(t: ArrayLike, alpha: float, sides: int) -> np.ndarray:
    frac = np.asarray(t, dtype=np.float64)
    if frac.ndim != 1 or not len(frac) or frac[0] <= 0 or np.any(np.diff(frac) <= 0):
        raise ValueError(f"information fractions must increase and be > 0, got {frac.tolist()}")
    if frac[-1] > 1 + 1e-12:
        raise ValueError(f"information fractions must be <= 1, got {frac.tolist()}")
    if not 0 < alpha < 1 or sides not in (1, 2):
        raise ValueError(f"want 0 < alpha < 1 and sides 1 or 2, got {alpha}, {sides}")
    return frac


def obf_spending(t: float | np.ndarray, alpha: float) -> np.ndarray:
    """The Lan-DeMets O'Brien-Fleming alpha spent by information fraction ``t``."""
    t = np.asarray(t, dtype=np.float64)
    return np.asarray(2 - 2 * norm.cdf(norm.ppf(1 - alpha / 2) / np.sqrt(t)))


def _grid(lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """Points and Simpson weights over ``[lo, hi]``."""
    x = np.linspace(lo, hi, _GRID)
    h = x[1] - x[0]
    w = np.full(_GRID, 2.0)
    w[1::2] = 4.0
    w[0] = w[-1] = 1.0
    return x, w * h / 3


class _Continuation:
    """The null density of ``B(t_k)`` over the region where no look has crossed yet."""

    def __init__(self) -> None:
        # grid, integration weights and density; None before the first look
        self.x: Any = None
        self.w: Any = None
        self.f: Any = None
        self.t = 0.0

    def cross(self, c: float, t: float, sides: int) -> float:
        """P(no crossing so far, then ``Z >= c`` at fraction ``t``; or ``|Z| >= c``)."""
        if self.f is None:  # the first look: Z_1 is standard normal
            return float(norm.sf(c) * sides)
        sd, hi = np.sqrt(t - self.t), c * np.sqrt(t)
        p = norm.sf((hi - self.x) / sd)
        if sides == 2:
            p = p + norm.cdf((-hi - self.x) / sd)
        return float(np.sum(self.w * self.f * p))

    def advance(self, c: float, t: float, sides: int) -> None:
        """Move to fraction ``t``, keeping the paths that did not cross ``c`` there."""
        hi = c * np.sqrt(t)
        x, w = _grid(-hi if sides == 2 else -_TAIL * np.sqrt(t), hi)
        sd = np.sqrt(t - self.t)
        if self.f is None:
            f = norm.pdf(x, scale=sd)
        else:  # Chapman-Kolmogorov: integrate the increment's density over the old grid
            f = (self.w * self.f) @ norm.pdf((x[None, :] - self.x[:, None]) / sd) / sd
        self.x, self.w, self.f, self.t = x, w, f, t


def crossing_probabilities(c: ArrayLike, t: ArrayLike, sides: int = 1) -> np.ndarray:
    """Null probability that the first crossing of boundaries ``c`` is at look k, per k."""
    frac = _check(t, 0.5, sides)
    state, out = _Continuation(), []
    for ck, tk in zip(np.asarray(c, dtype=np.float64), frac, strict=True):
        out.append(state.cross(ck, tk, sides))
        state.advance(ck, tk, sides)
    return np.array(out)


def spending_boundaries(t: ArrayLike, alpha: float, sides: int = 1) -> np.ndarray:
    """z boundaries spending the Lan-DeMets O'Brien-Fleming function at fractions ``t``.

    ``alpha`` is the one-sided level (``sides=1``) or the two-sided one (``sides=2``).
    """
    frac = _check(t, alpha, sides)
    spend = np.diff(np.concatenate([[0.0], obf_spending(frac, alpha)]))
    state, c = _Continuation(), []
    for tk, target in zip(frac, spend, strict=True):

        def excess(x: float, tk: float = tk, target: float = target) -> float:
            return state.cross(x, tk, sides) - target

        ck = brentq(excess, 0.0, 40.0, xtol=1e-10)
        state.advance(ck, tk, sides)
        c.append(ck)
    return np.array(c)


def classic_obf_boundaries(t: ArrayLike, alpha: float, sides: int = 1) -> np.ndarray:
    """O'Brien-Fleming's ``c_k = C / sqrt(t_k)``, ``C`` such that the total level is alpha."""
    frac = _check(t, alpha, sides)

    def excess(scale: float) -> float:
        return float(crossing_probabilities(scale / np.sqrt(frac), frac, sides).sum() - alpha)

    return np.asarray(brentq(excess, 0.1, 40.0, xtol=1e-8) / np.sqrt(frac))


def boundaries(kind: str, t: ArrayLike, alpha: float, sides: int = 1) -> np.ndarray:
    """The z boundaries of ``kind`` (one of :data:`BOUNDARIES`)."""
    if kind == "obrien-fleming":
        return spending_boundaries(t, alpha, sides)
    if kind == "obrien-fleming-classic":
        return classic_obf_boundaries(t, alpha, sides)
    raise ValueError(f"unknown boundaries {kind!r}; choose from {', '.join(BOUNDARIES)}")


def nominal_level(c: float | np.ndarray, sides: int = 1) -> np.ndarray:
    """The p-value a look's test must reach: ``1 - Phi(c)`` (one-sided), twice that two-sided."""
    return np.asarray(norm.sf(c) * sides)
