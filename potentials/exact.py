"""Exact solver for the causal Bellman bound on small finite confounded MDPs (CMDPs).

The paper (Theorem 1) upper-bounds the optimal interventional value V* of a CMDP from
observational data collected by a behaviour policy that sees a per-step confounder U:

    Vbar(s) = max_x [ P(x|s) (R~(s,x) + g * sum_s' T~(s'|s,x) Vbar(s'))
                      + (1 - P(x|s)) (b + g * max_s' Vbar(s')) ]

This module builds random finite CMDPs with strong confounding, computes the observational
(infinite-data) and sample-estimated models, and solves three fixed points exactly:

* ``true_optimal_value``   V* of the best policy pi(x|s) that does not see U (ground truth);
* ``naive_offline_value``  the ordinary Bellman optimum of the confounded model (biased);
* ``causal_bound``         the causal Bellman fixed point, ``outer="max"`` (Theorem 1, a sound
  upper bound on V*) or ``outer="behaviour"`` (the outer max replaced by E_{x~P(.|s)}, as in
  the paper's Algorithm 1; tighter, not guaranteed).

Why ``outer="max"`` is sound (for every action x, with w(x,u|s) = P(u|s) beta(x|s,u)):
    R(s,x) = sum_u P(u|s) r(s,x,u) = P(x|s) R~(s,x) + sum_u P(u|s)(1-beta(x|s,u)) r(s,x,u)
          <= P(x|s) R~(s,x) + (1 - P(x|s)) b,
and likewise sum_s' T(s'|s,x) V(s') <= P(x|s) sum_s' T~(s'|s,x) V(s') + (1-P(x|s)) max V.
So V* = max_x [R + g T V*] <= B V*; B is monotone and a g-contraction, hence
V* <= B^k V* -> Vbar. This needs U to be drawn afresh each step given s (Markov in s): a
persistent U would make the data a POMDP and break the identity above.

Why behaviour <= max: the behaviour backup averages the same per-action terms with weights
P(x|s) (summing to 1), so it is pointwise <= their max; both operators are monotone
contractions, so V_beh = B_beh V_beh <= B_max V_beh <= ... -> V_max.

Run ``python -m potentials.exact --report`` to print soundness shares and tightness.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from confounded_envs.argparsing import (
    OneLineErrorParser,
    finite_float,
    fraction,
    nonnegative_int,
    positive_int,
)
from confounded_envs.errors import UserError, run_cli

Outer = Literal["max", "behaviour"]


@dataclass(frozen=True)
class FiniteCMDP:
    """A finite CMDP. Axis order: s, x (action), u (confounder), s' (next state).

    Attributes:
        p_u: (S, U) P(u|s); U is drawn afresh at every step given the current state.
        beta: (S, U, X) behaviour policy beta(x|s,u); it sees the confounder.
        tau: (S, X, U, S) true transition tau(s'|s,x,u).
        reward: (S, X, U) deterministic reward r(s,x,u) in [0, b].
        b: known upper bound on the reward.
    """

    p_u: np.ndarray
    beta: np.ndarray
    tau: np.ndarray
    reward: np.ndarray
    b: float = 1.0

    def __post_init__(self) -> None:
        """Refuse arrays of the wrong shapes, non-distributions and rewards outside [0, b]."""
        for name, axes in (("p_u", "(S, U)"), ("reward", "(S, X, U)")):
            if np.ndim(getattr(self, name)) != axes.count(",") + 1:
                raise UserError(
                    f"FiniteCMDP: {name} must be an array of axes {axes}, got shape "
                    f"{np.shape(getattr(self, name))}; reshape it to {axes}."
                )
        s, u = self.p_u.shape
        x = self.reward.shape[1]
        want = {
            "beta": ((s, u, x), "(s, u, x)"),
            "tau": ((s, x, u, s), "(s, x, u, s')"),
            "reward": ((s, x, u), "(s, x, u)"),
        }
        for name, (shape, axes) in want.items():
            if np.shape(getattr(self, name)) != shape:
                raise UserError(
                    f"FiniteCMDP: {name} has shape {np.shape(getattr(self, name))}, but p_u "
                    f"{self.p_u.shape} and reward {self.reward.shape} make it {shape}; give it "
                    f"the axes {axes}."
                )
        for name, dist in (("p_u", self.p_u), ("beta", self.beta), ("tau", self.tau)):
            if not (np.all(dist >= 0) and np.allclose(dist.sum(-1), 1.0)):
                raise UserError(
                    f"FiniteCMDP: {name} must be >= 0 and sum to 1 over its last axis; "
                    f"normalise it ({name} / {name}.sum(-1, keepdims=True))."
                )
        if not (np.all(self.reward >= 0) and np.all(self.reward <= self.b)):
            raise UserError(
                f"FiniteCMDP: reward must lie in [0, b] = [0, {self.b}], got "
                f"[{np.min(self.reward)}, {np.max(self.reward)}]; rescale it or raise b."
            )

    @property
    def n_states(self) -> int:
        return self.p_u.shape[0]

    @property
    def n_actions(self) -> int:
        return self.reward.shape[1]

    @property
    def n_confounders(self) -> int:
        return self.p_u.shape[1]

    @classmethod
    def random(
        cls,
        n_states: int = 6,
        n_actions: int = 3,
        n_confounders: int = 3,
        *,
        seed: int | np.random.Generator = 0,
        confounding: float = 0.9,
        baseline_weight: float = 0.5,
        dirichlet: float = 0.5,
        expertise: float = 0.0,
    ) -> FiniteCMDP:
        """A random CMDP where U drives the behaviour policy, the reward and the transitions.

        U sets a per-(s,u) baseline reward and next-state distribution shared by all actions
        (weight ``baseline_weight``) on top of a per-(s,x,u) action effect. The behaviour
        policy plays a u-dependent preferred action with probability ``confounding`` (else
        uniform), so the observational R~, T~ mix each action's effect with a u-baseline that
        is correlated with the choice. ``confounding < 1`` keeps every propensity
        P(x|s) > 0 (Theorem 2's positivity assumption); ``confounding = 1`` leaves actions
        unseen.

        ``expertise`` sets how the preference relates to u: the myopically best action for
        u w.p. max(expertise, 0), the worst w.p. max(-expertise, 0), else a random
        u-dependent habit. A u-expert makes the naive estimate optimistic (one step:
        max_x R~ >= sum_x P(x|s) R~ = E_u max_x r >= max_x E_u r), so it never shows the
        naive value undershooting V*; the default habit (0) biases it both ways.

        Args:
            baseline_weight: share of the reward / transition decided by u alone.
            dirichlet: concentration of the random next-state distributions (small = peaky).
        """
        rng = np.random.default_rng(seed)
        s, x, u = n_states, n_actions, n_confounders
        p_u = rng.dirichlet(np.ones(u), size=s)
        effect = rng.random((s, x, u))
        baseline = rng.random((s, 1, u))
        reward = baseline_weight * baseline + (1 - baseline_weight) * effect
        t_base = rng.dirichlet(np.full(s, dirichlet), size=(s, 1, u))
        t_effect = rng.dirichlet(np.full(s, dirichlet), size=(s, x, u))
        tau = baseline_weight * t_base + (1 - baseline_weight) * t_effect
        tau = np.broadcast_to(tau, (s, x, u, s)).copy()
        # Preferred action for (s, u): myopic best w.p. max(expertise, 0), myopic worst
        # w.p. max(-expertise, 0), else a random u-dependent habit.
        draw = rng.random((s, u))
        preferred = rng.integers(x, size=(s, u))
        preferred = np.where(draw < expertise, effect.argmax(axis=1), preferred)
        preferred = np.where(draw < -expertise, effect.argmin(axis=1), preferred)
        beta = confounding * np.eye(x)[preferred] + (1 - confounding) / x
        return cls(p_u=p_u, beta=beta, tau=tau, reward=reward, b=1.0)


@dataclass(frozen=True)
class ObservationalModel:
    """What the offline data identifies: P(x|s), R~(s,x) = E[Y|s,x], T~(s'|s,x).

    For unseen pairs (P(x|s) = 0) R~ is 0 and T~ uniform; neither is ever used, since every
    backup weights them by P(x|s) or skips them.
    """

    p_x: np.ndarray  # (S, X)
    r_tilde: np.ndarray  # (S, X)
    t_tilde: np.ndarray  # (S, X, S)

    @property
    def seen(self) -> np.ndarray:
        """(S, X) mask of state-action pairs with positive propensity."""
        return self.p_x > 0


@dataclass(frozen=True)
class SolveInfo:
    """Convergence record of a fixed-point iteration.

    ``residuals[k]`` is ||V_{k+1} - V_k||_inf; for a g-contraction it shrinks by <= g a step.
    """

    iterations: int
    residuals: np.ndarray
    converged: bool


def interventional_model(cmdp: FiniteCMDP) -> tuple[np.ndarray, np.ndarray]:
    """R(s,x) = E_u[r(s,x,u)] and T(s'|s,x) = E_u[tau(s'|s,x,u)]: what do(x) experiences."""
    r = np.einsum("su,sxu->sx", cmdp.p_u, cmdp.reward)
    t = np.einsum("su,sxut->sxt", cmdp.p_u, cmdp.tau)
    return r, t


def _normalise_model(joint: np.ndarray, r_sum: np.ndarray, t_sum: np.ndarray) -> ObservationalModel:
    """Build the model from P(s,x)-weighted sums (exact weights or counts)."""
    n_s, n_x = joint.shape
    per_state = joint.sum(axis=1, keepdims=True)
    p_x = np.divide(joint, per_state, out=np.zeros_like(joint), where=per_state > 0)
    seen = joint > 0
    r_tilde = np.divide(r_sum, joint, out=np.zeros_like(r_sum), where=seen)
    t_tilde = np.full((n_s, n_x, n_s), 1.0 / n_s)
    t_tilde[seen] = t_sum[seen] / joint[seen][:, None]
    return ObservationalModel(p_x=p_x, r_tilde=r_tilde, t_tilde=t_tilde)


def observational_model(cmdp: FiniteCMDP) -> ObservationalModel:
    """The infinite-data observational model: conditioning on x mixes over P(u|s,x)."""
    w = np.einsum("su,sux->sxu", cmdp.p_u, cmdp.beta)  # P(x, u | s)
    r_sum = np.einsum("sxu,sxu->sx", w, cmdp.reward)
    t_sum = np.einsum("sxu,sxut->sxt", w, cmdp.tau)
    return _normalise_model(w.sum(axis=2), r_sum, t_sum)


def estimate_model(
    s: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    s_next: np.ndarray,
    n_states: int,
    n_actions: int,
) -> ObservationalModel:
    """Count-based estimate of the observational model; unseen actions get P(x|s) = 0."""
    counts = np.zeros((n_states, n_actions))
    np.add.at(counts, (s, x), 1.0)
    r_sum = np.zeros((n_states, n_actions))
    np.add.at(r_sum, (s, x), y)
    t_sum = np.zeros((n_states, n_actions, n_states))
    np.add.at(t_sum, (s, x, s_next), 1.0)
    return _normalise_model(counts, r_sum, t_sum)


def _categorical(rng: np.random.Generator, probs: np.ndarray) -> np.ndarray:
    """One draw per row of ``probs`` (..., K) by inverse CDF."""
    cdf = np.cumsum(probs, axis=-1)
    draw = rng.random(probs.shape[:-1])[..., None]
    return np.minimum((cdf < draw * cdf[..., -1:]).sum(axis=-1), probs.shape[-1] - 1)


def sample_transitions(
    cmdp: FiniteCMDP,
    n: int,
    seed: int | np.random.Generator = 0,
    *,
    reset_prob: float = 0.05,
    n_chains: int = 64,
) -> dict[str, np.ndarray]:
    """Offline transitions (s, x, y, s', u) from the behaviour policy.

    Sampling is episodic with random resets: ``n_chains`` behaviour-policy trajectories run
    in parallel from uniform start states; after each step a chain continues from s' or,
    with probability ``reset_prob``, restarts from a uniform state (geometric episodes of
    mean length 1/reset_prob). ``s_next`` is always the true successor, never the reset
    state. ``reset_prob=1`` gives i.i.d. uniform states. ``u`` is returned for diagnostics
    only; an offline learner must not use it.
    """
    rng = np.random.default_rng(seed)
    n_steps = -(-n // n_chains)
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("s", "x", "y", "s_next", "u")}
    state = rng.integers(cmdp.n_states, size=n_chains)
    for _ in range(n_steps):
        u = _categorical(rng, cmdp.p_u[state])
        x = _categorical(rng, cmdp.beta[state, u])
        s_next = _categorical(rng, cmdp.tau[state, x, u])
        step = (state, x, cmdp.reward[state, x, u], s_next, u)
        for key, val in zip(cols, step, strict=True):
            cols[key].append(val)
        reset = rng.random(n_chains) < reset_prob
        state = np.where(reset, rng.integers(cmdp.n_states, size=n_chains), s_next)
    # Interleave chains step by step, then trim to exactly n rows.
    return {k: np.stack(v).reshape(-1)[:n] for k, v in cols.items()}


def _iterate(
    backup: Callable[[np.ndarray], np.ndarray],
    v0: np.ndarray,
    tol: float,
    max_iter: int,
) -> tuple[np.ndarray, SolveInfo]:
    """Fixed-point iteration V <- backup(V) until the sup-norm step is <= tol."""
    v = np.asarray(v0, dtype=float).copy()
    residuals = []
    for _ in range(max_iter):
        v_new = backup(v)
        residuals.append(float(np.max(np.abs(v_new - v))))
        v = v_new
        if residuals[-1] <= tol:
            break
    res = np.asarray(residuals)
    return v, SolveInfo(iterations=len(res), residuals=res, converged=bool(res[-1] <= tol))


def _policy_iteration(r: np.ndarray, t: np.ndarray, gamma: float) -> np.ndarray:
    """Exact optimal value of a finite MDP (S, X) by policy iteration with linear solves."""
    n_s = r.shape[0]
    idx = np.arange(n_s)
    policy = r.argmax(axis=1)
    for _ in range(10 * n_s * r.shape[1] + 10):
        v = np.linalg.solve(np.eye(n_s) - gamma * t[idx, policy], r[idx, policy])
        q = r + gamma * t @ v
        # Switch only on a strict improvement so ties cannot make it cycle.
        better = q.max(axis=1) > q[idx, policy] + 1e-12
        if not better.any():
            return v
        policy = np.where(better, q.argmax(axis=1), policy)
    raise RuntimeError("policy iteration did not terminate")


def true_optimal_value(cmdp: FiniteCMDP, gamma: float) -> np.ndarray:
    """V*(s) of the best interventional policy pi(x|s) (blind to U), solved exactly.

    U is i.i.d. given s, so a U-blind policy faces the ordinary MDP (R, T) of
    ``interventional_model`` and a deterministic Markov policy is optimal.
    """
    r, t = interventional_model(cmdp)
    return _policy_iteration(r, t, gamma)


def naive_offline_value(
    model: ObservationalModel, gamma: float, tol: float = 1e-12, max_iter: int = 100_000
) -> np.ndarray:
    """Ordinary Bellman optimum of the confounded model (the biased estimate).

    The max runs over seen actions only (an offline learner has nothing for the others); a
    state with no data is treated as absorbing with reward 0.
    """
    seen = model.seen
    has_data = seen.any(axis=1)

    def backup(v: np.ndarray) -> np.ndarray:
        q = np.where(seen, model.r_tilde + gamma * model.t_tilde @ v, -np.inf)
        return np.where(has_data, q.max(axis=1), 0.0)

    v, _ = _iterate(backup, np.zeros(seen.shape[0]), tol, max_iter)
    return v


def causal_backup(
    model: ObservationalModel,
    v: np.ndarray,
    b: float,
    gamma: float,
    outer: Outer = "max",
    weight: np.ndarray | None = None,
) -> np.ndarray:
    """One application of the causal Bellman operator (either outer form).

    Per action: w (R~ + g T~ V) + (1 - w) (b + g max V), with the data's weight w = P(x|s)
    (Theorem 1) unless ``weight`` (S, X) gives another rule's (:mod:`potentials.exact_weights`).
    ``max`` takes the max over all actions, so an unseen action (P = 0) backs up b + g max V.
    ``behaviour`` averages with weights P(x|s); a state with no data puts its missing
    weight on b + g max V too, which keeps the operator a g-contraction and the bound
    trivial there.
    """
    w = model.p_x if weight is None else weight
    road_not_taken = b + gamma * v.max()
    per_action = w * (model.r_tilde + gamma * model.t_tilde @ v) + (1.0 - w) * road_not_taken
    if outer == "max":
        return per_action.max(axis=1)
    if outer == "behaviour":
        leftover = 1.0 - model.p_x.sum(axis=1)
        return (model.p_x * per_action).sum(axis=1) + leftover * road_not_taken
    raise UserError(f"outer must be 'max' or 'behaviour', got {outer!r}")


def causal_bound(
    model: ObservationalModel,
    b: float,
    gamma: float,
    outer: Outer = "max",
    tol: float = 1e-12,
    max_iter: int = 100_000,
    v0: np.ndarray | None = None,
    weight: np.ndarray | None = None,
) -> tuple[np.ndarray, SolveInfo]:
    """Fixed point of the causal Bellman equation by iteration from ``v0`` (default 0).

    ``outer="max"`` is Theorem 1 (sound: >= V* in every state). ``outer="behaviour"`` is
    the form of the paper's Algorithm 1 (pointwise <= the max form, but no guarantee).
    ``weight`` replaces P(x|s) as the data's weight (:func:`causal_backup`).
    """
    if v0 is None:
        v0 = np.zeros(model.p_x.shape[0])
    return _iterate(lambda v: causal_backup(model, v, b, gamma, outer, weight), v0, tol, max_iter)


def behaviour_bound(
    model: ObservationalModel, b: float = 1.0, gamma: float = 0.99, tol: float = 1e-12
) -> np.ndarray:
    """The behaviour-form fixed point (reference for a neural fit on one-hot states)."""
    return causal_bound(model, b, gamma, outer="behaviour", tol=tol)[0]


@dataclass(frozen=True)
class Comparison:
    """Per-state values of one CMDP under every estimator."""

    v_star: np.ndarray
    naive: np.ndarray
    v_max: np.ndarray
    v_behaviour: np.ndarray
    trivial: float

    def tightness(self, v: np.ndarray) -> float:
        """Mean over states of (V - V*) / (b/(1-g) - V*): 0 = exact, 1 = trivial bound."""
        return float(np.mean((v - self.v_star) / (self.trivial - self.v_star)))


def compare(cmdp: FiniteCMDP, gamma: float) -> Comparison:
    """Solve V*, the naive value and both causal bounds for one CMDP (infinite data)."""
    model = observational_model(cmdp)
    return Comparison(
        v_star=true_optimal_value(cmdp, gamma),
        naive=naive_offline_value(model, gamma),
        v_max=causal_bound(model, cmdp.b, gamma, "max")[0],
        v_behaviour=causal_bound(model, cmdp.b, gamma, "behaviour")[0],
        trivial=cmdp.b / (1 - gamma),
    )


def random_sizes(rng: np.random.Generator) -> tuple[int, int, int]:
    """(S, X, U) drawn from the small grid used by the tests and the report."""
    return int(rng.integers(3, 9)), int(rng.integers(2, 5)), int(rng.integers(2, 5))


def report(
    n_cmdps: int = 200,
    seed: int = 0,
    gamma: float = 0.9,
    confounding: float = 0.9,
    expertise: float = 0.0,
) -> dict[str, float]:
    """Soundness shares and tightness over random CMDPs (sizes from ``random_sizes``).

    ``*_states`` keys average a per-CMDP share of states; ``*_cmdps`` keys are the share of
    CMDPs where the event happens in at least one state (or, for ``_sound_cmdps``, in all).
    """
    rng = np.random.default_rng(seed)
    tol = 1e-8
    rows = []
    for _ in range(n_cmdps):
        s, x, u = random_sizes(rng)
        cmdp = FiniteCMDP.random(s, x, u, seed=rng, confounding=confounding, expertise=expertise)
        cmp = compare(cmdp, gamma)
        rows.append(
            {
                "max_sound_states": np.mean(cmp.v_max >= cmp.v_star - tol),
                "behaviour_sound_states": np.mean(cmp.v_behaviour >= cmp.v_star - tol),
                "behaviour_sound_cmdps": float(np.all(cmp.v_behaviour >= cmp.v_star - tol)),
                "behaviour_le_max_states": np.mean(cmp.v_behaviour <= cmp.v_max + tol),
                "naive_sound_states": np.mean(cmp.naive >= cmp.v_star - tol),
                "naive_undershoot_cmdps": float(np.any(cmp.naive < cmp.v_star - tol)),
                "naive_overshoot_cmdps": float(np.any(cmp.naive > cmp.v_star + tol)),
                "tightness_max": cmp.tightness(cmp.v_max),
                "tightness_behaviour": cmp.tightness(cmp.v_behaviour),
            }
        )
    return {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}


PROG = "python -m potentials.exact"


def build_parser() -> argparse.ArgumentParser:
    p = OneLineErrorParser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--report", action="store_true", help="print shares and tightness")
    p.add_argument("--n-cmdps", type=positive_int, default=200, help="CMDPs per column")
    p.add_argument("--seed", type=nonnegative_int, default=0)
    p.add_argument("--gamma", type=fraction, default=0.9, help="discount, in [0, 1)")
    p.add_argument("--confounding", type=finite_float, default=0.9)
    p.add_argument("--expertise", type=finite_float, nargs="+", default=[1.0, 0.0, -1.0])
    return p


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.report:
        parser.print_help()
        return 0
    print(
        f"{args.n_cmdps} random CMDPs per column, S in 3..8, X in 2..4, U in 2..4, "
        f"gamma={args.gamma}, confounding={args.confounding}, seed={args.seed}"
    )
    results = [
        report(args.n_cmdps, args.seed, args.gamma, args.confounding, e) for e in args.expertise
    ]
    print(f"| {'expertise':24s} | " + " | ".join(f"{e:7.2f}" for e in args.expertise) + " |")
    print(f"|{'-' * 26}|" + "|".join("-" * 9 for _ in args.expertise) + "|")
    for key in results[0]:
        print(f"| {key:24s} | " + " | ".join(f"{r[key]:7.4f}" for r in results) + " |")
    return 0


def main(argv: list[str] | None = None) -> int:
    """The CLI: a user mistake is one ``error:`` line and exit 2."""
    return run_cli(lambda: _main(argv), PROG, resumable=False)


if __name__ == "__main__":
    raise SystemExit(main())
