"""potentials.trex: snippet sampling, export through the env's evaluator, resume, ranking."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import confounded_envs  # noqa: F401  (registers the confounded IDs)
from confounded_envs.checkpoints import load_checkpoint
from confounded_envs.potential import MLPPotential
from potentials.export import write_checkpoint
from potentials.normalisation import OfflineArrays, normalise
from potentials.training import Trainer
from potentials.transitions import transitions_from_arrays
from potentials.trex import Episodes, TREXConfig, fit_trex, sample_pairs

ENV = "ConfoundedHopper-v5-mask2"
TINY = {"n_pairs": 1000, "hidden": 32, "lr": 1e-3, "val_fraction": 0.25, "n_val_pairs": 500}


def _ranked(n_eps: int = 40, seed: int = 0) -> OfflineArrays:
    """Episodes of 30-70 steps whose return is their level ``c``, seen noisily in ``s[:, 0]``."""
    rng = np.random.default_rng(seed)
    lens, c = rng.integers(30, 71, n_eps), rng.uniform(-1, 1, n_eps)
    ep = np.repeat(np.arange(n_eps), lens)
    s = rng.normal(size=(len(ep), 3)).astype(np.float32)
    s[:, 0] = c[ep] + 0.3 * rng.normal(size=len(ep))
    z = np.zeros(len(ep), bool)
    return OfflineArrays(
        s=s,
        x=np.zeros((len(ep), 1), np.float32),
        y=(c[ep] / lens[ep]).astype(np.float32),
        s_next=s,
        terminated=z,
        truncated=z,
        episode=ep,
    )


def test_snippet_pairs_follow_the_trex_rules():
    lens = np.array([20, 80, 50, 120, 35, 60])
    ep = np.repeat(np.arange(len(lens)), lens)
    y = np.zeros(len(ep))
    y[np.cumsum(lens) - 1] = [0.3, -1.0, 2.0, 0.1, 0.3, 5.0]  # exact returns: 0 and 4 tie
    eps = Episodes.from_arrays(ep, y)
    np.testing.assert_allclose(eps.ret.numpy(), [0.3, -1.0, 2.0, 0.1, 0.3, 5.0])
    rows, mask = sample_pairs(eps, 4000, 50, torch.Generator().manual_seed(0))
    first_ep = torch.as_tensor(ep)[rows[..., 0]]  # (P, 2) episode of each snippet
    ret = eps.ret[first_ep]
    assert (ret[:, 0] < ret[:, 1]).all()  # index 1 is the strictly better episode
    # Snippets are contiguous runs inside their episode, min(50, length) steps long.
    assert torch.equal(mask.sum(-1), eps.length[first_ep].clamp(max=50))
    steps = torch.arange(50)
    assert torch.equal(rows[mask], (rows[..., :1] + steps)[mask])
    assert (torch.as_tensor(ep)[rows] == first_ep[..., None]).all()
    # The better snippet starts no earlier in its episode than the worse one.
    t = rows[..., 0] - eps.start[first_ep]
    assert (t[:, 1] >= t[:, 0]).all() and (t[:, 1] > t[:, 0]).float().mean() > 0.3
    assert (t[:, 0] > 0).any()
    # Pairs cover every episode with a different-return partner (the two 0.3 never pair).
    assert set(first_ep.flatten().tolist()) == set(range(6))
    tie = {tuple(sorted(p)) for p in first_ep.tolist()}
    assert (0, 4) not in tie


def test_exported_potential_is_standardised_reward_in_the_env_evaluator(tmp_path):
    rng = np.random.default_rng(1)
    episodes = [
        {
            "observations": rng.normal(1.0, 2.0, size=(T + 1, 11)),
            "actions": rng.uniform(-1, 1, size=(T, 3)).astype(np.float32),
            "rewards": rng.normal(k / 4, 1.0, size=T),
            "terminations": np.r_[np.zeros(T - 1, bool), True],
            "truncations": np.zeros(T, bool),
        }
        for k, T in enumerate([30, 60, 45, 80, 25, 70, 55, 40])
    ]
    tr = transitions_from_arrays(episodes, ENV)
    arrays, norm, scale = normalise(tr)
    cfg = TREXConfig(epochs=1, **TINY)
    fit = fit_trex(arrays, cfg, tmp_path / "run", progress=False)
    assert fit.network == {"heads": ["r0"], "reduce": "mean"}
    weights = write_checkpoint(
        tmp_path / "ckpt",
        method="trex",
        tr=tr,
        fit=fit,
        norm=norm,
        scale=scale,
        config=cfg,
        gamma=0.99,
    )
    pot = MLPPotential(load_checkpoint(weights, obs_dim=10, env_id=ENV))
    with torch.no_grad():
        r = fit.extras["reward"](torch.as_tensor(norm(tr.obs)))[0].numpy()
    ref = (r - fit.extras["r_mean"]) / fit.extras["r_std"]
    got = pot(tr.obs)  # raw masked observations, as the env passes them
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-4)
    assert abs(got.mean()) < 1e-3 and abs(got.std() - 1.0) < 1e-2  # standardised on the data
    assert fit.extras["r_std"] != 1.0
    np.testing.assert_allclose(pot.row(tr.obs[5]), got[5], rtol=1e-5, atol=1e-5)


def test_killed_fit_resumes_to_the_same_weights(tmp_path, monkeypatch):
    arrays = _ranked(20)
    cfg = TREXConfig(epochs=3, **TINY)
    full = fit_trex(arrays, cfg, tmp_path / "full", progress=False)
    original = Trainer.run

    def killed_in_epoch_1(self, phase):
        fn = phase.epoch_fn

        def epoch(ep: int):
            out = fn(ep)  # the epoch trains, then the process dies before its snapshot
            if ep == 1:
                raise KeyboardInterrupt
            return out

        phase.epoch_fn = epoch
        return original(self, phase)

    with monkeypatch.context() as m:
        m.setattr(Trainer, "run", killed_in_epoch_1)
        with pytest.raises(KeyboardInterrupt):
            fit_trex(arrays, cfg, tmp_path / "killed", progress=False)
    resumed = fit_trex(arrays, cfg, tmp_path / "killed", progress=False)
    assert full.tensors.keys() == resumed.tensors.keys()
    assert all(np.array_equal(full.tensors[k], resumed.tensors[k]) for k in full.tensors)
    a, b = full.extras["reward"].state_dict(), resumed.extras["reward"].state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert full.history == resumed.history and len(resumed.history["trex"]) == 3


def test_learned_reward_ranks_episodes_by_return(tmp_path):
    arrays = _ranked(80)
    fit = fit_trex(arrays, TREXConfig(epochs=5, **TINY), tmp_path / "run", progress=False)
    last = fit.history["trex"][-1]
    assert last["val_acc"] > 0.8 and last["val_episode_acc"] > 0.8, last
    assert fit.history["trex"][0]["loss"] > last["loss"]
    with torch.no_grad():
        r = fit.extras["potential"](torch.as_tensor(arrays.s))[0].numpy()
    corr = [np.corrcoef(r, arrays.s[:, i])[0, 1] for i in range(3)]
    # r follows the return-driving feature, far more than the noise features (which the
    # snippet sums average out, so the loss barely constrains them).
    assert corr[0] > 0.8 and max(abs(corr[1]), abs(corr[2])) < 0.5 * corr[0], corr
