"""potentials.cql: the CQL potential (export through the env's evaluator, resume, conservatism)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import confounded_envs  # noqa: F401  (registers the confounded IDs)
from confounded_envs.checkpoints import load_checkpoint
from confounded_envs.potential import MLPPotential
from potentials.cql import CQLConfig, action_noise, expected_q, fit_cql
from potentials.export import write_checkpoint
from potentials.normalisation import OfflineArrays, normalise
from potentials.training import Trainer
from potentials.transitions import transitions_from_arrays

ENV = "ConfoundedHopper-v5-mask2"
TINY = {"batch_size": 250, "hidden": 32, "critic_lr": 1e-3, "actor_lr": 1e-3}


def _hopper_episodes(n: int, T: int, seed: int = 0) -> list[dict]:
    """Random Hopper-shaped episodes (11-dim obs, 3-dim actions), some terminated."""
    rng = np.random.default_rng(seed)
    return [
        {
            "observations": rng.normal(2.0, 3.0, size=(T + 1, 11)),
            "actions": rng.uniform(-1, 1, size=(T, 3)).astype(np.float32),
            "rewards": rng.normal(1.0, 2.0, size=T),
            "terminations": np.r_[np.zeros(T - 1, bool), k % 2 == 0],
            "truncations": np.r_[np.zeros(T - 1, bool), k % 2 == 1],
        }
        for k in range(n)
    ]


def _toy(n: int = 2000, seed: int = 0) -> tuple[OfflineArrays, np.ndarray]:
    """Narrow behaviour actions ``0.6 tanh(s[:2]) + noise``; reward independent of the action.

    Without the penalty nothing in the data tells logged and unlogged actions apart.
    """
    rng = np.random.default_rng(seed)
    s = rng.normal(size=(n, 3)).astype(np.float32)
    x = np.clip(0.6 * np.tanh(s[:, :2]) + 0.05 * rng.normal(size=(n, 2)), -1, 1)
    trunc = np.zeros(n, bool)
    trunc[49::50] = True
    arrays = OfflineArrays(
        s=s,
        x=x.astype(np.float32),
        y=(0.3 * s[:, 0]).astype(np.float32),
        s_next=np.roll(s, -1, 0),
        terminated=np.zeros(n, bool),
        truncated=trunc,
        episode=np.repeat(np.arange(n // 50), 50),
    )
    return arrays, x.astype(np.float32)


def test_exported_potential_is_expected_twin_min_q_in_the_env_evaluator(tmp_path):
    tr = transitions_from_arrays(_hopper_episodes(8, 40), ENV)
    arrays, norm, scale = normalise(tr)
    cfg = CQLConfig(epochs=1, potential_samples=7, layers=2, **TINY)
    fit = fit_cql(arrays, cfg, tmp_path / "run", progress=False)
    assert fit.network == {
        "heads": ["q0", "q1"],
        "reduce": "min",
        "actor": "actor",
        "action_noise": "action_noise",
        "log_std_bounds": [-5.0, 2.0],
    }
    weights = write_checkpoint(
        tmp_path / "ckpt",
        method="cql",
        tr=tr,
        fit=fit,
        norm=norm,
        scale=scale,
        config=cfg,
        gamma=cfg.gamma,
    )
    pot = MLPPotential(load_checkpoint(weights, obs_dim=10, env_id=ENV))
    noise = action_noise(cfg, 3)
    assert noise.shape == (7, 3) and torch.equal(noise, fit.extras["noise"])
    obs = tr.obs[::7]  # raw masked observations, as the env passes them
    with torch.no_grad():
        ref = expected_q(fit.extras["q"], fit.extras["actor"], torch.as_tensor(norm(obs)), noise)
    got = pot(obs)
    np.testing.assert_allclose(got, ref.numpy(), rtol=1e-4, atol=1e-4)
    assert np.std(got) > 1e-3  # a real function of the state, not a constant
    # The single-row hot path agrees with the batch.
    np.testing.assert_allclose(pot.row(obs[3]), got[3], rtol=1e-5, atol=1e-6)


def _killing_run(kill_at: int):
    """``Trainer.run`` that dies like a kill in epoch ``kill_at``: the epoch's work is lost."""
    original = Trainer.run

    def run(self, phase):
        fn = phase.epoch_fn

        def epoch(ep: int):
            out = fn(ep)
            if ep == kill_at:
                raise KeyboardInterrupt
            return out

        phase.epoch_fn = epoch
        return original(self, phase)

    return run


def test_killed_fit_resumes_to_the_same_weights(tmp_path, monkeypatch):
    arrays, _ = _toy(1000)
    cfg = CQLConfig(epochs=3, **TINY)
    full = fit_cql(arrays, cfg, tmp_path / "full", progress=False)
    with monkeypatch.context() as m:
        m.setattr(Trainer, "run", _killing_run(kill_at=1))
        with pytest.raises(KeyboardInterrupt):
            fit_cql(arrays, cfg, tmp_path / "killed", progress=False)
    resumed = fit_cql(arrays, cfg, tmp_path / "killed", progress=False)
    for name in ("q", "q_target", "actor"):
        a, b = full.extras[name].state_dict(), resumed.extras[name].state_dict()
        assert all(torch.equal(a[k], b[k]) for k in a), name
    assert full.extras["alpha"] == resumed.extras["alpha"] != 1.0  # tuned, and identically
    assert full.history == resumed.history and len(resumed.history["cql"]) == 3


def _q_gap(fit, arrays: OfflineArrays, x_data: np.ndarray) -> float:
    """Mean twin-min Q of the logged actions minus that of their mirror images ``-x``."""
    s, x = torch.as_tensor(arrays.s), torch.as_tensor(x_data)
    with torch.no_grad():
        q_data = fit.extras["q"](torch.cat([s, x], -1)).min(0).values
        q_ood = fit.extras["q"](torch.cat([s, -x], -1)).min(0).values
    return float((q_data - q_ood).mean())


def test_conservative_penalty_lowers_q_of_unlogged_actions(tmp_path):
    arrays, x = _toy()
    common = {"epochs": 20, "gamma": 0.9, **TINY}
    cql = fit_cql(arrays, CQLConfig(cql_alpha=5.0, **common), tmp_path / "cql", progress=False)
    plain = fit_cql(arrays, CQLConfig(cql_alpha=0.0, **common), tmp_path / "sac", progress=False)
    gap, gap_plain = _q_gap(cql, arrays, x), _q_gap(plain, arrays, x)
    last = cql.history["cql"][-1]
    assert gap > 1.0, gap  # logged actions clearly above the unlogged ones
    assert abs(gap_plain) < 0.3 * gap, (gap, gap_plain)  # and it is the penalty that does it
    assert last["q_random"] < last["q_data"] - 1.0
    assert last["cql_penalty"] < plain.history["cql"][-1]["cql_penalty"]
