"""Tests of the exact causal-Bellman solver on random finite CMDPs (fast, CPU only)."""

from __future__ import annotations

import numpy as np
import pytest

from confounded_envs.errors import UserError
from potentials.exact import (
    FiniteCMDP,
    behaviour_bound,
    causal_backup,
    causal_bound,
    compare,
    estimate_model,
    naive_offline_value,
    observational_model,
    random_sizes,
    report,
    sample_transitions,
    true_optimal_value,
)

GAMMA = 0.9
TOL = 1e-8
SEEDS = range(50)


def random_cmdp(seed: int, **kwargs) -> FiniteCMDP:
    """A random CMDP whose sizes also come from the seed."""
    rng = np.random.default_rng(seed)
    return FiniteCMDP.random(*random_sizes(rng), seed=rng, **kwargs)


@pytest.mark.parametrize("outer", ["max", "behaviour"])
def test_contraction_and_unique_fixed_point(outer: str) -> None:
    for seed in SEEDS:
        cmdp = random_cmdp(seed)
        model = observational_model(cmdp)
        v, info = causal_bound(model, cmdp.b, GAMMA, outer)
        assert info.converged and info.residuals[-1] <= 1e-12
        # Each step shrinks the sup-norm step by at least gamma (plus float rounding).
        res = info.residuals
        assert np.all(res[1:] <= GAMMA * res[:-1] + 1e-13), seed
        # Direct check of ||BV1 - BV2|| <= gamma ||V1 - V2|| on random pairs.
        rng = np.random.default_rng(seed)
        v1, v2 = rng.uniform(0, 10, size=(2, cmdp.n_states))
        gap = np.abs(
            causal_backup(model, v1, cmdp.b, GAMMA, outer)
            - causal_backup(model, v2, cmdp.b, GAMMA, outer)
        ).max()
        assert gap <= GAMMA * np.abs(v1 - v2).max() + 1e-12
        # Unique fixed point: start from above the trivial bound and from random values.
        for v0 in (np.full(cmdp.n_states, 2 * cmdp.b / (1 - GAMMA)), rng.normal(0, 5, v.shape)):
            v_other, _ = causal_bound(model, cmdp.b, GAMMA, outer, v0=v0)
            np.testing.assert_allclose(v_other, v, atol=1e-9)


@pytest.mark.parametrize("expertise", [1.0, 0.0, -1.0])
@pytest.mark.parametrize("confounding", [0.9, 1.0])
@pytest.mark.parametrize("gamma", [0.5, 0.9, 0.99])
def test_max_form_upper_bounds_v_star(expertise: float, confounding: float, gamma: float) -> None:
    """Theorem 1: sound in every state, including behaviours that leave actions unseen."""
    # gamma = 0.99 needs ~10x the iterations; fewer seeds keep the file fast.
    for seed in SEEDS if gamma < 0.99 else range(20):
        cmdp = random_cmdp(seed, expertise=expertise, confounding=confounding)
        v_bar, _ = causal_bound(observational_model(cmdp), cmdp.b, gamma, "max")
        assert np.all(v_bar >= true_optimal_value(cmdp, gamma) - TOL), seed
        assert np.all(v_bar <= cmdp.b / (1 - gamma) + TOL)


def test_naive_value_is_not_an_upper_bound_under_confounding() -> None:
    violated = [
        np.any(
            naive_offline_value(observational_model(c), GAMMA) < true_optimal_value(c, GAMMA) - TOL
        )
        for c in map(random_cmdp, SEEDS)
    ]
    share = float(np.mean(violated))
    print(f"naive undershoots V* somewhere in {share:.0%} of {len(violated)} CMDPs")
    assert share >= 0.1


def test_naive_value_is_exact_without_confounding() -> None:
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        s, x, _ = random_sizes(rng)
        cmdp = FiniteCMDP.random(s, x, 1, seed=rng)
        naive = naive_offline_value(observational_model(cmdp), GAMMA)
        np.testing.assert_allclose(naive, true_optimal_value(cmdp, GAMMA), atol=1e-9)


def test_behaviour_form_is_tighter_but_not_guaranteed() -> None:
    shares, tight_max, tight_beh = [], [], []
    for seed in SEEDS:
        cmp = compare(random_cmdp(seed), GAMMA)
        # B_beh V <= B_max V pointwise and both are monotone, so V_beh <= V_max.
        assert np.all(cmp.v_behaviour <= cmp.v_max + TOL), seed
        shares.append(np.mean(cmp.v_behaviour >= cmp.v_star - TOL))
        tight_max.append(cmp.tightness(cmp.v_max))
        tight_beh.append(cmp.tightness(cmp.v_behaviour))
    print(
        f"behaviour form >= V* in {np.mean(shares):.1%} of states; tightness "
        f"max {np.mean(tight_max):.3f}, behaviour {np.mean(tight_beh):.3f}"
    )
    assert np.mean(tight_beh) < np.mean(tight_max)
    # No guarantee: an anti-expert behaviour concentrates P(x|s) on bad actions.
    failures = [
        np.any(cmp.v_behaviour < cmp.v_star - TOL)
        for cmp in (compare(random_cmdp(seed, expertise=-1.0), GAMMA) for seed in SEEDS)
    ]
    assert any(failures)


def test_report_keys_and_soundness() -> None:
    out = report(n_cmdps=10, seed=1)
    assert out["max_sound_states"] == 1.0 and out["behaviour_le_max_states"] == 1.0
    assert 0.0 <= out["tightness_behaviour"] <= out["tightness_max"] <= 1.0


def test_sample_transitions_shapes_and_confounder_marginal() -> None:
    cmdp = random_cmdp(3)
    data = sample_transitions(cmdp, 20_001, seed=0, reset_prob=1.0)
    assert set(data) == {"s", "x", "y", "s_next", "u"}
    assert all(len(v) == 20_001 for v in data.values())
    assert data["s"].dtype.kind == "i" and data["y"].dtype.kind == "f"
    np.testing.assert_array_equal(data["y"], cmdp.reward[data["s"], data["x"], data["u"]])
    # With i.i.d. uniform states the confounder follows sum_s P(u|s) / S.
    freq = np.bincount(data["u"], minlength=cmdp.n_confounders) / len(data["u"])
    np.testing.assert_allclose(freq, cmdp.p_u.mean(axis=0), atol=0.02)


def test_estimate_model_marks_unseen_actions() -> None:
    s = np.array([0, 0, 1])
    x = np.array([0, 0, 1])
    model = estimate_model(s, x, np.array([1.0, 0.0, 0.5]), np.array([1, 0, 1]), 3, 2)
    np.testing.assert_allclose(model.p_x, [[1, 0], [0, 1], [0, 0]])
    np.testing.assert_allclose(model.r_tilde[0, 0], 0.5)
    np.testing.assert_allclose(model.t_tilde[0, 0], [0.5, 0.5, 0.0])
    v = np.array([1.0, 2.0, 3.0])
    # Unseen action in a seen state, and a state with no data: road not taken b + g max V.
    assert causal_backup(model, v, 1.0, GAMMA, "max")[0] == pytest.approx(1 + GAMMA * 3)
    assert causal_backup(model, v, 1.0, GAMMA, "behaviour")[2] == pytest.approx(1 + GAMMA * 3)


def test_estimated_bound_approaches_exact_one() -> None:
    sizes = (1_000, 10_000, 100_000)
    errors = {"max": np.zeros(len(sizes)), "behaviour": np.zeros(len(sizes))}
    for seed in range(3):
        cmdp = random_cmdp(seed)
        exact = observational_model(cmdp)
        for i, n in enumerate(sizes):
            data = sample_transitions(cmdp, n, seed=seed)
            est = estimate_model(
                data["s"], data["x"], data["y"], data["s_next"], cmdp.n_states, cmdp.n_actions
            )
            for outer, err in errors.items():
                v_hat, _ = causal_bound(est, cmdp.b, GAMMA, outer)
                v_ref, _ = causal_bound(exact, cmdp.b, GAMMA, outer)
                err[i] += np.abs(v_hat - v_ref).max() / 3
    print({k: np.round(v, 4).tolist() for k, v in errors.items()})
    for err in errors.values():
        assert err[-1] < err[0] and err[-1] < 0.05 * cmdp.b / (1 - GAMMA)
    # behaviour_bound is the same fixed point, for the neural comparison.
    np.testing.assert_allclose(
        behaviour_bound(exact, cmdp.b, GAMMA), causal_bound(exact, cmdp.b, GAMMA, "behaviour")[0]
    )


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda c: {"p_u": c.p_u[0]}, r"p_u must be an array of axes \(S, U\), got shape \(3,\)"),
        (lambda c: {"reward": c.reward[0]}, r"reward must be an array of axes \(S, X, U\)"),
        (
            lambda c: {"beta": c.beta[1:]},
            r"beta has shape \(7, 3, 3\), .* make it \(8, 3, 3\); give it the axes \(s, u, x\)",
        ),
        (lambda c: {"tau": c.tau[..., 1:]}, "tau has shape"),
        (lambda c: {"p_u": 2 * c.p_u}, r"p_u must be >= 0 and sum to 1 .* normalise it"),
        (lambda c: {"beta": -c.beta}, "beta must be >= 0"),
        (lambda c: {"b": 0.1}, r"reward must lie in \[0, b\] = \[0, 0.1\], .* or raise b"),
    ],
)
def test_bad_cmdp_is_a_user_error(change, match: str) -> None:
    """Refused with one line naming the array and the fix (not an assert: python -O
    removes those)."""
    c = random_cmdp(0)  # S, X, U = 8, 3, 3
    parts = {"p_u": c.p_u, "beta": c.beta, "tau": c.tau, "reward": c.reward, "b": c.b}
    with pytest.raises(UserError, match=match) as e:
        FiniteCMDP(**{**parts, **change(c)})
    assert "\n" not in str(e.value)


def test_unknown_outer_is_a_user_error() -> None:
    cmdp = random_cmdp(0)
    model = observational_model(cmdp)
    with pytest.raises(UserError, match="outer must be 'max' or 'behaviour', got 'min'"):
        causal_backup(model, np.zeros(cmdp.n_states), 1.0, GAMMA, "min")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "argv, says",
    [
        (["--report", "--n-cmdps", "0"], "--n-cmdps: must be an integer > 0, got '0'"),
        (["--report", "--gamma", "1"], "--gamma: must be a number in [0, 1), got '1'"),
    ],
)
def test_cli_bad_input_is_one_error_line(argv, says, capsys):
    from potentials.exact import main

    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1 and says in err[0]


def test_cli_report_prints_the_table(capsys):
    from potentials.exact import main

    assert main(["--report", "--n-cmdps", "2", "--expertise", "0"]) == 0
    out = capsys.readouterr().out
    assert "2 random CMDPs per column" in out and "| expertise" in out


def _one_state(reward, beta, b):
    """One state, two actions, two equally likely confounders; ``beta[u]`` the
    behaviour's action distribution under u, ``reward[x][u]``."""
    return FiniteCMDP(
        p_u=np.array([[0.5, 0.5]]),
        beta=np.array([beta], dtype=float),
        tau=np.ones((1, 2, 2, 1)),
        reward=np.array([reward], dtype=float),
        b=b,
    )


def test_a_confounded_one_state_cmdp_solved_by_hand():
    # The behaviour takes x = u, which pays 1 (x != u pays 0): the data show reward 1 for
    # both actions, but a policy blind to u gets 1/2 whatever it does.
    g = 0.9
    cmdp = _one_state(reward=[[1, 0], [0, 1]], beta=[[1, 0], [0, 1]], b=2.0)
    model = observational_model(cmdp)
    np.testing.assert_allclose(model.p_x, [[0.5, 0.5]])
    np.testing.assert_allclose(model.r_tilde, [[1.0, 1.0]])
    np.testing.assert_allclose(true_optimal_value(cmdp, g), [0.5 / (1 - g)])
    np.testing.assert_allclose(naive_offline_value(model, g), [1.0 / (1 - g)])  # biased up
    # Theorem 1 per action: 0.5 (1 + g V) + 0.5 (b + g V) = 1.5 + g V.
    v, info = causal_bound(model, cmdp.b, g, "max")
    assert info.converged
    np.testing.assert_allclose(v, [1.5 / (1 - g)], rtol=1e-9)


def test_an_unseen_action_makes_the_behaviour_form_unsound_by_hand():
    # The behaviour never takes x = 1, which pays 0.8 always; x = 0 pays 0.2 or 0.6.
    g = 0.9
    cmdp = _one_state(reward=[[0.2, 0.6], [0.8, 0.8]], beta=[[1, 0], [1, 0]], b=1.0)
    model = observational_model(cmdp)
    np.testing.assert_array_equal(model.seen, [[True, False]])
    np.testing.assert_allclose(true_optimal_value(cmdp, g), [0.8 / (1 - g)])
    np.testing.assert_allclose(naive_offline_value(model, g), [0.4 / (1 - g)])  # seen x only
    # The max form backs the unseen action up as b + g V: V = 1 / (1 - g), sound.
    np.testing.assert_allclose(causal_bound(model, cmdp.b, g, "max")[0], [1 / (1 - g)], rtol=1e-9)
    # The behaviour form weights actions by P(x|s), so the unseen one never counts:
    # V = 0.4 + g V, below V* = 8.
    v_beh = causal_bound(model, cmdp.b, g, "behaviour")[0]
    np.testing.assert_allclose(v_beh, [0.4 / (1 - g)], rtol=1e-9)
    assert v_beh[0] < true_optimal_value(cmdp, g)[0]
