"""The causal upper bound (Algorithm 1): its pieces, exactness against the finite-CMDP
solver, and resume after a kill."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from potentials import exact
from potentials.causal import (
    CausalConfig,
    Prepared,
    _target,
    alternatives,
    fit_causal,
    fit_value,
    relative_density,
)
from potentials.nets import TanhGaussian
from potentials.normalisation import OfflineArrays
from potentials.training import ConfigMismatch, Trainer

SMALL = dict(hidden=16, value_layers=2, model_layers=1, batch_size=64, n_alternatives=5)


def _arrays(n=600, d=4, a=2, seed=0) -> OfflineArrays:
    rng = np.random.default_rng(seed)
    s = rng.standard_normal((n, d)).astype(np.float32)
    x = np.tanh(rng.standard_normal((n, a)) + s[:, :a]).astype(np.float32)
    term = np.zeros(n, bool)
    term[99::100] = True
    trunc = np.zeros(n, bool)
    trunc[49::100] = True
    return OfflineArrays(
        s=s,
        x=x,
        y=(s[:, 0] + x[:, 0]).astype(np.float32),
        s_next=(s + 0.1 * rng.standard_normal((n, d))).astype(np.float32),
        terminated=term,
        truncated=trunc,
        episode=np.arange(n) // 50,
    )


def test_alternatives_are_pushed_away_clipped_and_p_is_relative_density():
    torch.manual_seed(0)
    cfg = CausalConfig(**{**SMALL, "n_alternatives": 25})
    policy = TanhGaussian(4, 3, 16, 1, squash=True)
    model = TanhGaussian(7, 4, 16, 1, squash=False)
    s = torch.randn(32, 4)
    x = torch.rand(32, 3) * 2 - 1
    gen = torch.Generator().manual_seed(0)
    p, s_alt = alternatives(policy, model, s, x, cfg, gen)
    assert p.shape == (32,) and s_alt.shape == (32, 25, 4)
    assert ((p > 0) & (p < 1)).all()
    # Reproduce the pushed actions with the same draws and check the gap rule.
    gen = torch.Generator().manual_seed(0)
    mu, log_std = policy.dist(s)
    raw = torch.tanh(mu + log_std.exp() * torch.randn((25, 32, 3), generator=gen))
    gap = raw - x
    pushed = torch.where(gap.abs() < 0.1, x + torch.where(gap >= 0, 0.1, -0.1), raw).clamp(-1, 1)
    # The alternatives the fit uses are these, and they keep the gap rule.
    _, x_alt, _ = relative_density(policy, s, x, cfg, torch.Generator().manual_seed(0))
    torch.testing.assert_close(x_alt, pushed)
    assert (gap.abs() < 0.1).any()  # some were pushed
    dist_ok = ((x_alt - x).abs() >= 0.1 - 1e-6) | (x_alt.abs() == 1.0)
    assert dist_ok.all()
    lp = policy.log_prob_from(mu, log_std, x).clamp(-50, -0.01)
    # the authors' order: the alternatives' mean log density is clamped
    lp_alt = policy.log_prob_from(mu, log_std, pushed).mean(0).clamp(-50, -0.01)
    expected = lp.exp() / (lp.exp() + lp_alt.exp())
    torch.testing.assert_close(p, expected, rtol=1e-5, atol=1e-6)


class _ConstV(torch.nn.Module):
    """Twin 'networks' with known outputs: the value is the first state coordinate."""

    def forward(self, x, dtype=None):
        return torch.stack([x[:, 0], x[:, 0] + 1.0])  # min is x[:, 0]


def test_target_formula_on_known_numbers():
    cfg = CausalConfig(gamma=0.5)
    s_next = torch.tensor([[2.0], [2.0]])
    s_alt = torch.tensor([[[1.0], [4.0]], [[1.0], [0.5]]])  # best alternative 4, then 1
    p = torch.tensor([0.25, 0.5])
    y = torch.tensor([1.0, 1.0])
    done = torch.tensor([0.0, 1.0])
    got = _target(_ConstV(), p, s_alt, s_next, y, done, b=3.0, vmin=-100, vmax=100, cfg=cfg)
    # row 0: 0.25*(1 + 0.5*2) + 0.75*(3 + 0.5*max(4, 2)) = 0.5 + 3.75 = 4.25
    # row 1 (terminal): 0.5*1 + 0.5*3 = 2.0 (V_not never below V(s'): irrelevant here)
    torch.testing.assert_close(got, torch.tensor([4.25, 2.0]))
    clipped = _target(_ConstV(), p, s_alt, s_next, y, done, b=3.0, vmin=-1, vmax=3, cfg=cfg)
    # The target clipped: row 0 is 0.5 + 0.75*(3 + 0.5*3) = 3.875 (4.25 unclamped), to 3
    torch.testing.assert_close(clipped, torch.tensor([3.0, 2.0]))
    ceiling = _target(_ConstV(), p, s_alt, s_next, y, done, b=1.0, vmin=-1, vmax=3, cfg=cfg)
    # V clamped, the target not: the best alternative 4 counts as 3, so row 0 is
    # 0.25*(1 + 0.5*2) + 0.75*(1 + 0.5*3) = 2.375 (2.75 unclamped); row 1: 0.5 + 0.5 = 1
    torch.testing.assert_close(ceiling, torch.tensor([2.375, 1.0]))
    floor = _target(_ConstV(), p, s_alt, s_next, y, done, b=3.0, vmin=2.5, vmax=10, cfg=cfg)
    # V(s') = 2 raised to 2.5: row 0: 0.25*(1 + 0.5*2.5) + 0.75*(3 + 0.5*4) = 4.3125;
    # row 1 (terminal): 2.0, raised to the floor 2.5
    torch.testing.assert_close(floor, torch.tensor([4.3125, 2.5]))


@pytest.mark.slow  # ~7 s on one thread (481 s with the 2 threads it used to set)
def test_phase2_lands_on_the_exact_behaviour_form_bound(tmp_path):
    """With exact propensities and every state as an alternative, phase 2 is the sample
    version of the exact solver's behaviour-form backup and must converge to it."""
    gamma = 0.9
    cmdp = exact.FiniteCMDP.random(n_states=5, n_actions=3, n_confounders=3, seed=0)
    d = exact.sample_transitions(cmdp, 20000, seed=0)
    model = exact.estimate_model(d["s"], d["x"], d["y"], d["s_next"], cmdp.n_states, cmdp.n_actions)
    v_exact = exact.behaviour_bound(model, b=1.0, gamma=gamma)
    eye = torch.eye(cmdp.n_states)
    n = len(d["s"])
    t = {
        "s": eye[d["s"]],
        "x": torch.zeros(n, 1),
        "y": torch.tensor(d["y"]).float(),
        "s_next": eye[d["s_next"]],
        "terminated": torch.zeros(n, dtype=torch.bool),
        "truncated": torch.zeros(n, dtype=torch.bool),
    }
    prep = Prepared(
        p=torch.tensor(model.p_x[d["s"], d["x"]]).float(),
        s_alt=eye[None].expand(n, -1, -1),
        s_next=t["s_next"],
    )
    cfg = CausalConfig(
        gamma=gamma,
        value_epochs=40,
        batch_size=256,
        value_lr=1e-3,
        tau=0.05,
        target_update_every=1,
        hidden=64,
        value_layers=2,
        weight_decay=0.0,
    )
    v, _ = fit_value(
        t,
        prep,
        cfg,
        Trainer(tmp_path, {}, 0, progress=False),
        b=1.0,
        vmin=0.0,
        vmax=1 / (1 - gamma),
    )
    with torch.no_grad():
        v_neural = v(eye).min(0).values.numpy()
    np.testing.assert_allclose(v_neural, v_exact, atol=0.15)  # scale b/(1-gamma) = 10
    v_star = exact.true_optimal_value(cmdp, gamma)
    assert (v_exact >= v_star).all() and (v_neural >= v_star).all()


def _kill_at(monkeypatch, epoch_to_fail):
    """Make Trainer raise KeyboardInterrupt once, when the given epoch is about to run."""
    real = Trainer.run
    state = {"armed": True}

    def run(self, phase):
        fn = phase.epoch_fn

        def wrapped(ep):
            if state["armed"] and phase.name == "phase2_value" and ep == epoch_to_fail:
                state["armed"] = False
                raise KeyboardInterrupt
            return fn(ep)

        phase.epoch_fn = wrapped
        return real(self, phase)

    monkeypatch.setattr(Trainer, "run", run)


def test_killed_fit_resumes_to_identical_weights(tmp_path, monkeypatch):
    cfg = CausalConfig(model_epochs=2, value_epochs=4, **SMALL)
    ref = fit_causal(_arrays(), cfg, tmp_path / "ref", progress=False)
    _kill_at(monkeypatch, 2)
    with pytest.raises(KeyboardInterrupt):
        fit_causal(_arrays(), cfg, tmp_path / "killed", progress=False)
    assert (tmp_path / "killed" / "phase2_value.pt").exists()
    resumed = fit_causal(_arrays(), cfg, tmp_path / "killed", progress=False)
    for k, v in ref.tensors.items():
        np.testing.assert_array_equal(v, resumed.tensors[k])
    assert resumed.history["phase2_value"] == ref.history["phase2_value"]
    rows = (tmp_path / "killed" / "phase2_value.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 4  # header + one row per epoch, no duplicates


def test_other_config_in_same_run_dir_is_refused(tmp_path):
    cfg = CausalConfig(model_epochs=1, value_epochs=1, **SMALL)
    fit_causal(_arrays(), cfg, tmp_path, progress=False)
    with pytest.raises(ConfigMismatch, match="another configuration"):
        fit_causal(
            _arrays(),
            CausalConfig(model_epochs=1, value_epochs=1, tau=0.01, **SMALL),
            tmp_path,
            progress=False,
        )


def test_a_fit_from_before_an_option_resumes_only_under_its_old_value(tmp_path):
    import json

    cfg = CausalConfig(model_epochs=1, value_epochs=1, alternatives_clamp="each", **SMALL)
    fit_causal(_arrays(), cfg, tmp_path, progress=False)
    saved = tmp_path / "config.json"
    old = json.loads(saved.read_text())
    del old["alternatives_clamp"]  # as the fits before the option wrote it
    saved.write_text(json.dumps(old))
    fit_causal(_arrays(), cfg, tmp_path, progress=False)  # "each": what they did
    saved.write_text(json.dumps(old))
    with pytest.raises(ConfigMismatch, match="alternatives_clamp"):  # not today's default
        fit_causal(_arrays(), CausalConfig(model_epochs=1, value_epochs=1, **SMALL), tmp_path,
                   progress=False)  # fmt: skip


def test_a_fit_is_not_resumed_under_other_library_versions(tmp_path):
    import json

    cfg = CausalConfig(model_epochs=1, value_epochs=1, **SMALL)
    fit_causal(_arrays(), cfg, tmp_path, progress=False)
    versions = json.loads((tmp_path / "versions.json").read_text())
    assert versions["torch"] == torch.__version__ and "numpy" in versions
    fit_causal(_arrays(), cfg, tmp_path, progress=False)  # the same versions: resumes
    (tmp_path / "versions.json").write_text(json.dumps({**versions, "torch": "2.0.0"}))
    with pytest.raises(ConfigMismatch, match=r"torch 2\.0\.0 then, .* pip install torch==2\.0\.0"):
        fit_causal(_arrays(), cfg, tmp_path, progress=False)


def test_fresh_and_precomputed_alternatives_both_train(tmp_path):
    cfg = dict(model_epochs=1, value_epochs=2, **SMALL)
    a = fit_causal(_arrays(), CausalConfig(**cfg), tmp_path / "a", progress=False)
    b = fit_causal(
        _arrays(), CausalConfig(fresh_alternatives=True, **cfg), tmp_path / "b", progress=False
    )
    for out in (a, b):
        phase2 = out.history["phase2_value"]
        assert np.isfinite(phase2[-1]["value_loss"])
        # The nets start near 0 and the upper-bound targets lie far above (the ceiling is
        # b / (1 - gamma)): training moves the mean value up. (The TD loss itself need not
        # fall: its targets move with the nets.)
        assert phase2[-1]["mean_value"] > phase2[0]["mean_value"]
        assert out.network["reduce"] == "min" and len(out.network["clip"]) == 2
    # p's record for the checkpoint: the same draws (one chunk) give the same record
    assert a.records["propensity"] == b.records["propensity"]
    assert a.records["propensity"]["n_states"] == 600


def test_relative_density_counts_the_log_densities_at_each_clamp():
    torch.manual_seed(0)
    cfg = CausalConfig(**{**SMALL, "log_density_min": -3.0, "log_density_max": -1.0})
    policy = TanhGaussian(4, 3, 16, 1, squash=True)
    s, x = torch.randn(64, 4), torch.rand(64, 3) * 2 - 1
    p, x_alt, hits = relative_density(policy, s, x, cfg, torch.Generator().manual_seed(0))
    mu, log_std = policy.dist(s)
    lp, lp_alt = policy.log_prob_from(mu, log_std, x), policy.log_prob_from(mu, log_std, x_alt)
    assert (hits["taken_at_min"], hits["taken_at_max"]) == (
        int((lp <= -3).sum()), int((lp >= -1).sum())
    )  # fmt: skip
    assert 0 < sum(hits.values()) < 64 * (1 + SMALL["n_alternatives"])  # some, not all
    # The authors' order (the default): the alternatives' mean is clamped, once a state.
    expected = torch.sigmoid(lp.clamp(-3, -1) - lp_alt.mean(0).clamp(-3, -1))
    torch.testing.assert_close(p, expected)
    mean = lp_alt.mean(0)
    assert hits["alternatives_at_min"] == int((mean <= -3).sum())
    assert hits["alternatives_at_max"] == int((mean >= -1).sum())
    # "each", the packaged fits' order: every alternative's log density, then the mean.
    each = dataclasses.replace(cfg, alternatives_clamp="each")
    p_each, _, hits_each = relative_density(policy, s, x, each, torch.Generator().manual_seed(0))
    torch.testing.assert_close(
        p_each, torch.sigmoid(lp.clamp(-3, -1) - lp_alt.clamp(-3, -1).mean(0))
    )
    assert hits_each["alternatives_at_min"] == int((lp_alt <= -3).sum())
    assert hits_each["alternatives_at_max"] == int((lp_alt >= -1).sum())
    assert not torch.equal(p, p_each)  # these draws straddle a clamp


def test_run_dir_refuses_other_data(tmp_path):
    cfg = CausalConfig(model_epochs=1, value_epochs=1, **SMALL)
    fit_causal(_arrays(seed=0), cfg, tmp_path, progress=False)
    with pytest.raises(ConfigMismatch, match="other data"):
        fit_causal(_arrays(seed=1), cfg, tmp_path, progress=False)


def test_nan_loss_never_becomes_the_selected_state(tmp_path):
    from potentials.training import Phase

    net = torch.nn.Linear(1, 1)
    losses = iter([float("nan"), 2.0, 1.0, float("nan")])

    def epoch(ep):
        with torch.no_grad():
            net.weight.fill_(ep)
        return {"val": next(losses)}

    Trainer(tmp_path, {}, 0, progress=False).run(
        Phase("p", 4, {"net": net}, {}, epoch, select={"net": "val"})
    )
    assert net.weight.item() == 2.0  # the epoch with the lowest finite loss


def test_more_value_epochs_continue_to_the_same_weights(tmp_path):
    cfg = dict(model_epochs=1, **SMALL)
    ref = fit_causal(
        _arrays(), CausalConfig(value_epochs=3, **cfg), tmp_path / "ref", progress=False
    )
    fit_causal(_arrays(), CausalConfig(value_epochs=1, **cfg), tmp_path / "grow", progress=False)
    grown = fit_causal(
        _arrays(), CausalConfig(value_epochs=3, **cfg), tmp_path / "grow", progress=False
    )
    for k, v in ref.tensors.items():
        np.testing.assert_array_equal(v, grown.tensors[k])
    with pytest.raises(ConfigMismatch, match="already holds 3 epochs"):
        fit_causal(
            _arrays(), CausalConfig(value_epochs=2, **cfg), tmp_path / "grow", progress=False
        )
