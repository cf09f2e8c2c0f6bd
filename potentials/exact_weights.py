"""The causal bound's data weight, exactly, on finite CMDPs whose actions sample a line.

The causal fit weighs the data's branch by ``p``
(:attr:`potentials.causal.CausalConfig.propensity`); Theorem 1 weighs it by P(x|s). On a
finite CMDP whose X actions are a grid on [-1, 1] (:func:`ordered_cmdp`: rewards and
transitions smooth in the action, a behaviour policy playing a discretised Gaussian
around an action that depends on the confounder), each rule has an exact analogue
(:func:`data_weight`), and the bound each gives is solved exactly and compared with V*
and with the behaviour's own value (:func:`compare_rules`):

- ``theorem``: P(x|s), the probability of the grid cell (Theorem 1: sound);
- ``paper``: ``sigmoid(log P(x|s) - mean_k log P(x_k|s))`` with K alternatives drawn
  from P(.|s) and pushed at least ``gap`` from x, the fit's default rule (the grid's
  densities P / cell width give the same differences), averaged over the draws as the
  regression averages over the data's rows;
- ``box``: the behaviour's mass within ``gap`` of x, the fit's ``propensity="box"``
  (with the density constant on each cell; at ``gap`` = half a cell it is ``theorem``);
- ``constant``: the same weight ``level`` everywhere (a control: the paper's rule's
  level without its variation; founded on nothing).

``benchmarks/propensity_rules_tabular.py`` tabulates them (docs/informativeness.md).

Example:
    >>> cmdp, grid = ordered_cmdp(n_states=4, n_actions=5, seed=0)
    >>> model = observational_model(cmdp)
    >>> w = data_weight(model, grid, "box", gap=0.25)  # half a cell: the cell itself
    >>> bool(np.allclose(w, data_weight(model, grid, "theorem")))
    True
"""

from __future__ import annotations

import typing
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import stats

from potentials.exact import (
    FiniteCMDP,
    ObservationalModel,
    _iterate,
    causal_bound,
    observational_model,
    true_optimal_value,
)

__all__ = [
    "RULES",
    "Form",
    "Rule",
    "RuleResult",
    "behaviour_value",
    "compare_rules",
    "data_weight",
    "fit_form_bound",
    "ordered_cmdp",
    "pushed_alternatives",
    "road_states",
]

Rule = Literal["theorem", "paper", "box", "constant"]
RULES: tuple[Rule, ...] = typing.get_args(Rule)


def ordered_cmdp(
    n_states: int = 30,
    n_actions: int = 21,
    n_confounders: int = 3,
    *,
    seed: int | np.random.Generator = 0,
    spread: float = 0.2,
    smoothness: float = 0.4,
    baseline_weight: float = 0.5,
    expertise: float = 1.0,
    floor: float = 0.01,
) -> tuple[FiniteCMDP, np.ndarray]:
    """A random CMDP with X actions on a grid of [-1, 1], and the grid.

    Each (s, u) has a best action ``c``; the reward is ``baseline_weight`` of a
    u-baseline plus a Gaussian bump of width ``smoothness`` around ``c``, and the next
    state mixes a u-baseline with two per-state distributions blended linearly in the
    action, so both vary smoothly with it. The behaviour policy sees u and plays a
    discretised Gaussian of spread ``spread`` around ``expertise * c + (1 - expertise) h``
    (``h`` a random habit), mixed with ``floor`` of uniform (every P(x|s) > 0).
    """
    rng = np.random.default_rng(seed)
    s, x, u = n_states, n_actions, n_confounders
    grid = np.linspace(-1.0, 1.0, x)
    p_u = rng.dirichlet(np.ones(u), size=s)
    best = rng.uniform(-1.0, 1.0, (s, u))
    bump = np.exp(-((grid[None, :, None] - best[:, None, :]) ** 2) / (2 * smoothness**2))
    reward = baseline_weight * rng.random((s, 1, u)) + (1 - baseline_weight) * bump
    t_base = rng.dirichlet(np.full(s, 0.5), size=(s, 1, u))
    t_lo, t_hi = (rng.dirichlet(np.full(s, 0.5), size=(s, 1, 1)) for _ in range(2))
    blend = ((1 + grid) / 2)[None, :, None, None]
    t_action = blend * t_hi + (1 - blend) * t_lo
    tau = baseline_weight * t_base + (1 - baseline_weight) * t_action
    centre = expertise * best + (1 - expertise) * rng.uniform(-1.0, 1.0, (s, u))
    gauss = np.exp(-((grid[None, None, :] - centre[..., None]) ** 2) / (2 * spread**2))
    beta = (1 - floor) * gauss / gauss.sum(-1, keepdims=True) + floor / x
    cmdp = FiniteCMDP(
        p_u=p_u, beta=beta, tau=np.broadcast_to(tau, (s, x, u, s)).copy(), reward=reward
    )
    return cmdp, grid


def _box_weight(p_x: np.ndarray, grid: np.ndarray, gap: float) -> np.ndarray:
    """(S, X) mass within ``gap`` of each action, the density constant on each cell."""
    cell = grid[1] - grid[0]
    lo, hi = grid[:, None] - gap, grid[:, None] + gap  # the box of each taken action
    overlap = np.minimum(hi, grid[None, :] + cell / 2) - np.maximum(lo, grid[None, :] - cell / 2)
    share = np.clip(overlap, 0.0, cell) / cell  # (X taken, X cell)
    return p_x @ share.T


def pushed_alternatives(
    p_x: np.ndarray, grid: np.ndarray, gap: float, k: int, draws: int, seed: int
) -> np.ndarray:
    """(S, X, D, K) grid indices of K alternatives per draw, from P(.|s), pushed at least
    ``gap`` from each taken action (away from it, upwards on a tie; onto the first grid
    point at least ``gap`` away, clipped to the grid's ends), as the fit pushes its
    alternatives."""
    rng = np.random.default_rng(seed)
    n_s, n_x = p_x.shape
    cdf = np.cumsum(p_x, axis=1)
    u = rng.random((n_s, draws, k))
    raw = grid[np.minimum((u[..., None] > cdf[:, None, None, :]).sum(-1), n_x - 1)]
    diff = raw[:, None] - grid[None, :, None, None]  # (S, X, D, K)
    up, pushed = diff >= 0, np.abs(diff) < gap
    pos = (grid[None, :, None, None] + np.where(up, gap, -gap) - grid[0]) / (grid[1] - grid[0])
    # a pushed action snaps outwards (onto the first grid point at least gap away)
    snapped = np.where(up, np.ceil(pos - 1e-6), np.floor(pos + 1e-6))
    idx = np.where(pushed, snapped, np.rint((raw[:, None] - grid[0]) / (grid[1] - grid[0])))
    return np.clip(idx, 0, n_x - 1).astype(int)


def _paper_weight(
    p_x: np.ndarray,
    grid: np.ndarray,
    alt: np.ndarray,
    clamp: tuple[float, float],
    alternatives_clamp: str = "mean",
) -> np.ndarray:
    """(S, X) the paper's rule for the alternatives ``alt`` (S, X, D, K), averaged over D;
    ``alternatives_clamp`` as the fit's (``CausalConfig.alternatives_clamp``): ``mean``
    clamps the alternatives' mean log density, ``each`` every one before the mean."""
    if alternatives_clamp not in ("mean", "each"):
        raise ValueError(f"alternatives_clamp must be 'mean' or 'each', got {alternatives_clamp!r}")
    raw = np.log(np.maximum(p_x, 1e-300) / (grid[1] - grid[0]))
    taken = np.clip(raw, *clamp)

    def alternatives_mean(lp: np.ndarray) -> np.ndarray:  # (S, X, D) over the K draws
        n_s = len(p_x)
        return np.take_along_axis(lp, alt.reshape(n_s, -1), 1).reshape(alt.shape).mean(-1)

    if alternatives_clamp == "mean":
        lp_alt = np.clip(alternatives_mean(raw), *clamp)
    else:
        lp_alt = alternatives_mean(taken)
    return (1 / (1 + np.exp(-(taken[..., None] - lp_alt)))).mean(-1)


def data_weight(
    model: ObservationalModel,
    grid: np.ndarray,
    rule: Rule,
    *,
    gap: float = 0.1,
    k: int = 25,
    draws: int = 200,
    seed: int = 0,
    clamp: tuple[float, float] = (-50.0, -0.01),
    alternatives_clamp: str = "mean",
    level: float = 0.5,
) -> np.ndarray:
    """(S, X) the data's weight under ``rule`` (the module's list), from the model's P(x|s).

    ``gap`` is the fit's ``min_action_gap`` (the push, and the box's half-width), ``k``
    its ``n_alternatives``, ``clamp`` its log-density clamp (of the paper's rule) and
    ``alternatives_clamp`` where it applies to the alternatives (the fit's option),
    ``draws`` how many draws of the K alternatives the paper's rule averages; ``level``
    the ``constant`` rule's weight.
    """
    if rule == "theorem":
        return model.p_x.copy()
    if rule == "box":
        return _box_weight(model.p_x, grid, gap)
    if rule == "paper":
        alt = pushed_alternatives(model.p_x, grid, gap, k, draws, seed)
        return _paper_weight(model.p_x, grid, alt, clamp, alternatives_clamp)
    if rule == "constant":
        return np.full_like(model.p_x, level)
    raise ValueError(f"rule must be one of {RULES}, got {rule!r}")


def behaviour_value(model: ObservationalModel, gamma: float) -> np.ndarray:
    """V^beta(s), the behaviour policy's own value (what the data's return-to-go estimates)."""
    r = (model.p_x * model.r_tilde).sum(1)
    t = np.einsum("sx,sxt->st", model.p_x, model.t_tilde)
    return np.linalg.solve(np.eye(len(r)) - gamma * t, r)


@dataclass(frozen=True)
class RuleResult:
    """One rule's bound on one CMDP: soundness, tightness and ranking, per outer form."""

    sound_share: float
    """share of states where the bound is at least V*"""
    tightness: float
    """mean over states of (bound - V*) / (ceiling - V*): 0 exact, 1 trivial"""
    spearman_behaviour: float
    """Spearman over states of the bound with the behaviour's value V^beta"""
    spearman_optimal: float
    """Spearman over states of the bound with V*"""
    weight_median: float
    """median of the data's weight over the behaviour's (s, x), weighted by P(x|s)"""


def _weighted_median(w: np.ndarray, p_x: np.ndarray) -> float:
    order = np.argsort(w, axis=None)
    cum = np.cumsum(p_x.reshape(-1)[order])
    return float(w.reshape(-1)[order][np.searchsorted(cum, cum[-1] / 2)])


def road_states(model: ObservationalModel, alt: np.ndarray, seed: int = 1) -> np.ndarray:
    """(S, X, D, 1 + K) next states of the fit's road not taken: per draw, the logged next
    state ``s' ~ T~(.|s, x)`` first, then each alternative's ``s'_k ~ T~(.|s, x_k)`` (the
    fit's model predicts them from the same confounded data)."""
    rng = np.random.default_rng(seed)
    n_s, n_x, draws, _ = alt.shape
    cdf = np.cumsum(model.t_tilde, axis=-1)  # (S, X, S)
    states = np.arange(n_s)[:, None, None]
    out = np.empty((n_s, n_x, draws, 1 + alt.shape[-1]), dtype=int)
    for j in range(n_x):  # one taken action at a time: (S, D, 1 + K, S) rows of the CDF
        actions = np.concatenate([np.full((n_s, draws, 1), j), alt[:, j]], axis=-1)
        u = rng.random(actions.shape)[..., None]
        out[:, j] = np.minimum((u > cdf[states, actions]).sum(-1), n_s - 1)
    return out


def fit_form_bound(
    model: ObservationalModel,
    weight: np.ndarray,
    next_states: np.ndarray,
    b: float,
    gamma: float,
    tol: float = 1e-9,
    max_iter: int = 100_000,
    v0: np.ndarray | None = None,
) -> np.ndarray:
    """The fixed point (iterated from ``v0``, default 0) of the fit's own target (Algorithm
    1), averaged over the data:

        sum_x P(x|s) [w (R~ + g T~ V) + (1 - w) (b + g V_not)],

    with ``V_not`` the mean over draws of the largest ``V`` among the logged next state and
    the alternatives' (:func:`road_states`), where Theorem 1 has ``max_s' V``. A
    g-contraction (the mean of maxima moves by at most the largest move of V)."""

    def backup(v: np.ndarray) -> np.ndarray:
        v_not = v[next_states].max(-1).mean(-1)  # (S, X)
        per_action = weight * (model.r_tilde + gamma * model.t_tilde @ v)
        per_action = per_action + (1.0 - weight) * (b + gamma * v_not)
        return (model.p_x * per_action).sum(1)

    start = np.zeros(len(model.p_x)) if v0 is None else v0
    return _iterate(backup, start, tol, max_iter)[0]


Form = Literal["behaviour", "max", "fit"]
"""the bound's form: the two of :func:`potentials.exact.causal_bound` (Theorem 1's road
not taken, ``max_s' V``), and ``fit``, the behaviour form with the fit's road not taken
(:func:`fit_form_bound`)"""


def compare_rules(
    cmdp: FiniteCMDP,
    grid: np.ndarray,
    gamma: float,
    rules: dict[str, dict[str, typing.Any]],
    forms: tuple[Form, ...] = ("behaviour", "max", "fit"),
    tol: float = 1e-9,
    road_draws: int = 20,
) -> dict[Form, dict[str, RuleResult]]:
    """Each named rule's exact bound against V* and V^beta, for each form (:data:`Form`).

    ``rules`` maps a name to :func:`data_weight`'s keywords, e.g.
    ``{"box 0.3": {"rule": "box", "gap": 0.3}}``; the ``fit`` form pushes its
    alternatives (``road_draws`` draws of 25) by the rule's ``gap`` (default 0.1).
    """
    model = observational_model(cmdp)
    v_star = true_optimal_value(cmdp, gamma)
    v_beh = behaviour_value(model, gamma)
    ceiling = cmdp.b / (1 - gamma)
    out: dict[Form, dict[str, RuleResult]] = {f: {} for f in forms}
    for name, kwargs in rules.items():
        w = data_weight(model, grid, **kwargs)
        median = _weighted_median(w, model.p_x)
        bounds: dict[str, np.ndarray] = {}  # each outer form's, solved once
        for form in forms:
            outer = "behaviour" if form == "fit" else form
            if outer not in bounds:
                bounds[outer] = causal_bound(model, cmdp.b, gamma, outer, tol=tol, weight=w)[0]
            v = bounds[outer]
            if form == "fit":  # from the behaviour form's bound: close, so fewer iterations
                gap = kwargs.get("gap", 0.1)
                alt = pushed_alternatives(model.p_x, grid, gap, 25, road_draws, 0)
                v = fit_form_bound(model, w, road_states(model, alt), cmdp.b, gamma, tol, v0=v)
            out[form][name] = RuleResult(
                sound_share=float(np.mean(v >= v_star - 1e-6)),
                tightness=float(np.mean((v - v_star) / (ceiling - v_star))),
                spearman_behaviour=float(stats.spearmanr(v, v_beh).statistic),
                spearman_optimal=float(stats.spearmanr(v, v_star).statistic),
                weight_median=median,
            )
    return out
