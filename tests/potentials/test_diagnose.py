"""RCIT diagnostics: a planted confounder is found, the noise control is not, the CLI runs."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from confounded_envs.errors import UserError
from confounded_envs.registration import register_confounded
from potentials.diagnose import (
    NOISE_DIM,
    TESTS,
    DiagnosticRow,
    diagnose,
    format_table,
    full_observations,
    main,
    rcit,
)
from potentials.transitions import transitions_from_arrays

CONFOUNDER, INERT = 2, 9


def _synthetic_episodes(n_episodes: int = 40, T: int = 50, seed: int = 0) -> list[dict]:
    """Hopper-shaped (11-dim obs, 3-dim action) episodes where the action, the next visible
    state and the reward depend strongly on dim 2, and dim 9 is i.i.d. noise nothing reads."""
    rng = np.random.default_rng(seed)
    episodes = []
    for _ in range(n_episodes):
        obs = np.zeros((T + 1, 11))
        obs[0] = rng.normal(size=11)
        actions = np.zeros((T, 3))
        for t in range(T):
            s = obs[t]
            actions[t] = np.tanh([2 * s[CONFOUNDER], -2 * s[CONFOUNDER] + 0.3 * s[0], s[1]])
            # Noisy enough that x does not pin down s_2 (the return test conditions on x).
            actions[t] += 0.3 * rng.normal(size=3)
            nxt = 0.5 * s + 0.1 * rng.normal(size=11)
            nxt[[0, 1, 3, 4, 5, 6]] += 2 * np.sin(2 * s[CONFOUNDER])
            nxt[[0, 1, 5]] += 0.5 * actions[t]
            # dim 2 persists (AR(1)), so it also drives future rewards, as a real state would.
            nxt[CONFOUNDER] = 0.9 * s[CONFOUNDER] + 0.44 * rng.normal()
            nxt[INERT] = rng.normal()
            obs[t + 1] = nxt
        rewards = 2 * obs[:-1, CONFOUNDER] + 0.1 * actions[:, 0]
        episodes.append(
            {
                "observations": obs,
                "actions": actions,
                "rewards": rewards,
                "terminations": np.zeros(T, bool),
                "truncations": np.r_[np.zeros(T - 1, bool), True],
            }
        )
    return episodes


@pytest.fixture(scope="module")
def synthetic():
    # Mask 5 on purpose: diagnose must rebuild the full observation from any split.
    return transitions_from_arrays(_synthetic_episodes(), register_confounded("Hopper-v5", [5]))


@pytest.fixture(scope="module")
def rows(synthetic) -> dict[tuple[int, str], DiagnosticRow]:
    out = diagnose(synthetic, dims=[CONFOUNDER, INERT], n=2000, seed=0, repeats=3, progress=False)
    return {(r.dim, r.test): r for r in out}


def test_full_observations_rebuilds_the_split(synthetic):
    obs, next_obs = full_observations(synthetic)
    raw = _synthetic_episodes()
    np.testing.assert_allclose(obs[:50], raw[0]["observations"][:-1], rtol=1e-6)
    np.testing.assert_allclose(next_obs[:50], raw[0]["observations"][1:], rtol=1e-6)


def test_rows_cover_dims_tests_and_noise(rows):
    assert set(rows) == {(d, t) for d in (CONFOUNDER, INERT, NOISE_DIM) for t in TESTS}
    assert all(r.n == 2000 for r in rows.values())
    assert rows[(NOISE_DIM, "return")].label == "noise control"
    assert rows[(CONFOUNDER, "return")].label == "thigh joint angle"  # from registry.yaml


@pytest.mark.parametrize("test", TESTS)
def test_confounder_is_dependent_noise_is_not(rows, test):
    conf, noise = rows[(CONFOUNDER, test)], rows[(NOISE_DIM, test)]
    assert conf.p_value < 1e-3 and conf.z_score > 5
    assert noise.p_value > 0.01 and noise.z_score < 3
    assert conf.statistic > 2 * noise.statistic


@pytest.mark.parametrize("test", TESTS)
def test_inert_dim_is_independent(rows, test):
    inert, conf = rows[(INERT, test)], rows[(CONFOUNDER, test)]
    assert inert.p_value > 0.01 and inert.z_score < 3
    assert inert.statistic < conf.statistic / 2


def test_seeded_and_leaves_global_rng_alone(synthetic):
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    kwargs = dict(dims=[CONFOUNDER], n=300, seed=3, tests=["policy"], repeats=2, progress=False)
    a = diagnose(synthetic, **kwargs)
    assert np.array_equal(np.random.get_state()[1], before)
    b = diagnose(synthetic, **kwargs)
    assert a == b


def test_rcit_constant_column_is_nan_not_crash():
    rng = np.random.default_rng(0)
    z = np.c_[rng.normal(size=(200, 2)), np.ones(200)]  # a constant conditioning column
    assert all(np.isnan(v) for v in rcit(np.ones(200), rng.normal(size=200), z))
    stat, p, score = rcit(z[:, 0] + 0.1 * rng.normal(size=200), z[:, :1], z[:, 1:])
    assert stat > 0 and 0 <= p < 1e-3 and score > 5
    # No conditioning column left: the unconditional RIT, still with a null z-score.
    stat, p, score = rcit(z[:, 0] + 0.1 * rng.normal(size=200), z[:, :1], z[:, 2:])
    assert stat > 0 and 0 <= p < 1e-3 and score > 5


def test_bad_arguments(synthetic):
    with pytest.raises(ValueError, match="outside 0..10"):
        diagnose(synthetic, dims=[11], progress=False)
    with pytest.raises(ValueError, match="unknown tests"):
        diagnose(synthetic, tests=["reward"], progress=False)
    with pytest.raises(ValueError, match="base_id"):
        diagnose(["confounded/hopper/simple-v0"], progress=False)
    with pytest.raises(UserError, match="repeats must be at least 1"):
        diagnose(synthetic, repeats=0, progress=False)
    with pytest.raises(UserError, match="not Walker2d-v5; pass base_id='Hopper-v5'"):
        diagnose(synthetic, "Walker2d-v5", progress=False)


def test_cli_user_error_is_one_line(minari_tmp, capsys):
    assert main(["--task", "Hopper-v5", "--dataset", "confounded/hopper/none-v0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("python -m potentials.diagnose: error: ") and "Traceback" not in err


def test_format_table_leaves_a_missing_return_row_blank(rows):
    """A dim without its return row (rows filtered by the caller) gets an empty ratio cell;
    this was a KeyError."""
    kept = [r for r in rows.values() if (r.dim, r.test) != (INERT, "return")]
    line = next(ln for ln in format_table(kept).splitlines() if ln.startswith(f"| {INERT} |"))
    assert line.endswith("|  |")


def test_format_table_has_one_line_per_dim(rows):
    text = format_table(list(rows.values()))
    lines = text.splitlines()
    assert len(lines) == 2 + 3
    assert lines[-1].startswith("| noise | noise control |")
    assert "return x noise" in lines[0]


def test_cli_end_to_end(tiny_levels, tmp_path, capsys):
    out = tmp_path / "diag"
    args = [
        "--task",
        "Hopper-v5",
        "--n",
        "300",
        "--dims",
        "1,2",
        "--out",
        str(out),
        "--repeats",
        "1",
        "--no-progress",
    ]
    for ds in tiny_levels:
        args += ["--dataset", ds]
    assert main(args) == 0
    with (out / "rcit.csv").open() as f:
        table = list(csv.DictReader(f))
    assert [(r["dim"], r["test"]) for r in table] == [
        (str(d), t) for d in (1, 2, NOISE_DIM) for t in TESTS
    ]
    assert all(0 <= float(r["p_value"]) <= 1 and float(r["statistic"]) >= 0 for r in table)
    assert all(np.isfinite(float(r["z_score"])) for r in table)
    doc = json.loads((out / "rcit.json").read_text())
    assert doc["task"] == "Hopper-v5" and doc["datasets"] == tiny_levels and doc["n"] == 300
    assert doc["repeats"] == 1 and "--repeats 1" in doc["command"]
    assert len(doc["rows"]) == 9
    assert (out / "rcit.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    printed = capsys.readouterr().out
    assert "| noise | noise control |" in printed and "rcit.csv" in printed
