"""The causal fit's rules for the data weight p (``CausalConfig.propensity``): the box
mass of the fitted policy, and the rules' exact analogues on finite CMDPs."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from potentials import exact
from potentials.causal import (
    CausalConfig,
    data_weight,
    fit_causal,
    plateaued,
    relative_density,
)
from potentials.exact_weights import (
    behaviour_value,
    compare_rules,
    fit_form_bound,
    ordered_cmdp,
    pushed_alternatives,
    road_states,
)
from potentials.exact_weights import data_weight as tab_weight
from potentials.nets import TanhGaussian
from tests.potentials.test_causal import SMALL, _arrays, _kill_at


def _policy(seed=0, a=3):
    torch.manual_seed(seed)
    return TanhGaussian(4, a, 16, 1, squash=True)


def test_box_mass_matches_monte_carlo_of_the_squashed_policy():
    policy = _policy()
    s = torch.randn(6, 4)
    x = torch.rand(6, 3) * 1.8 - 0.9
    x[0, 0] = 0.97  # a box that reaches the action bound
    mu, log_std = policy.dist(s)
    mass = policy.box_mass_from(mu, log_std, x, 0.3)
    draws = torch.tanh(mu + log_std.exp() * torch.randn(200_000, *mu.shape))
    inside = ((draws - x).abs() <= 0.3).all(-1).float().mean(0)
    torch.testing.assert_close(mass, inside, atol=4e-3, rtol=0)


def test_box_mass_grows_with_the_radius_to_one():
    policy = _policy(1)
    s, x = torch.randn(50, 4), torch.rand(50, 3) * 2 - 1
    mu, log_std = policy.dist(s)
    masses = [policy.box_mass_from(mu, log_std, x, r) for r in (0.0, 0.05, 0.2, 0.8, 2.0)]
    assert (masses[0] == 0).all()
    for lo, hi in zip(masses, masses[1:], strict=False):
        assert (hi >= lo).all()
    torch.testing.assert_close(masses[-1], torch.ones(50))


def test_box_rule_draws_the_paper_rules_alternatives_and_weighs_by_the_box_mass():
    policy = _policy(2)
    s, x = torch.randn(40, 4), torch.rand(40, 3) * 2 - 1
    paper, box = CausalConfig(), CausalConfig(propensity="box", min_action_gap=0.3)
    p_paper, alt_paper, _ = relative_density(policy, s, x, paper, torch.Generator().manual_seed(0))
    p_box, alt_box, hits = data_weight(policy, s, x, box, torch.Generator().manual_seed(0))
    # the same draws; the box rule pushes them out of its own (wider) box
    assert (((alt_box - x).abs() >= 0.3 - 1e-6) | (alt_box.abs() == 1)).all()
    assert not torch.equal(alt_paper, alt_box)
    torch.testing.assert_close(p_box, policy.box_mass_from(*policy.dist(s), x, 0.3))
    assert set(hits.values()) == {0}  # no log density is clamped
    p_same, _, _ = data_weight(policy, s, x, paper, torch.Generator().manual_seed(0))
    torch.testing.assert_close(p_same, p_paper)  # the default is the paper's rule


def test_a_fit_with_the_box_rule_records_its_p(tmp_path):
    cfg = CausalConfig(model_epochs=1, value_epochs=2, propensity="box", **SMALL)
    out = fit_causal(_arrays(), cfg, tmp_path / "box", progress=False)
    rec = out.records["propensity"]
    assert rec["n_states"] == 600 and 0 <= rec["quantiles"]["0.5"] <= 1
    assert set(rec["share_at_clamp"].values()) == {0.0} and rec["rule"] == "box"


def test_an_unknown_rule_is_refused_in_the_library_and_on_the_command_line(capsys):
    with pytest.raises(Exception, match="propensity must be one of 'paper', 'box', got 'bx'"):
        CausalConfig(propensity="bx")
    with pytest.raises(Exception, match="propensity='box' needs min_action_gap > 0"):
        CausalConfig(propensity="box", min_action_gap=0.0)
    from potentials.fit import parse_args

    with pytest.raises(SystemExit) as e:
        parse_args(["--env", "ConfoundedHopper-v5-mask2", "--dataset", "d", "--propensity", "bx"])
    assert e.value.code == 2
    assert "invalid choice: 'bx'" in capsys.readouterr().err
    _, cfg = parse_args(["--env", "E", "--dataset", "d", "--propensity", "box"])
    assert cfg.propensity == "box"


# ---- the exact analogues (potentials.exact_weights) ----


def _model(seed=0, **kw):
    cmdp, grid = ordered_cmdp(n_states=8, n_actions=11, seed=seed, **kw)
    return cmdp, grid, exact.observational_model(cmdp)


def test_the_tabular_box_mass_is_the_theorems_cell_at_half_a_cell_and_grows_to_one():
    _, grid, model = _model()
    cell = grid[1] - grid[0]
    np.testing.assert_allclose(tab_weight(model, grid, "box", gap=cell / 2), model.p_x)
    ws = [tab_weight(model, grid, "box", gap=g) for g in (cell / 2, 0.3, 0.7, 2.5)]
    for lo, hi in zip(ws, ws[1:], strict=False):
        assert (hi >= lo - 1e-12).all()
    np.testing.assert_allclose(ws[-1], 1.0)


def test_the_tabular_paper_rule_is_one_half_for_a_uniform_policy_without_a_push():
    _, grid, model = _model()
    uniform = exact.ObservationalModel(
        p_x=np.full_like(model.p_x, 1 / model.p_x.shape[1]),
        r_tilde=model.r_tilde,
        t_tilde=model.t_tilde,
    )
    np.testing.assert_allclose(tab_weight(uniform, grid, "paper", gap=0.0, draws=5), 0.5)
    # a peaked policy: its mode outweighs its pushed alternatives, its tails do not
    _, _, peaked = _model(spread=0.1, floor=0.001)
    w = tab_weight(peaked, grid, "paper", gap=0.2)
    mode = peaked.p_x.argmax(1)
    tail = peaked.p_x.argmin(1)
    rows = np.arange(len(mode))
    assert (w[rows, mode] > 0.5).all() and (w[rows, tail] < 0.5).all()


def test_the_tabular_paper_rule_clamps_where_the_fit_does():
    _, grid, model = _model(spread=0.1, floor=0.001)
    alt = pushed_alternatives(model.p_x, grid, 0.1, 5, 3, seed=0)
    raw = np.log(model.p_x / (grid[1] - grid[0]))  # densities up to 1 / 0.1: above -0.01
    n_s = len(raw)
    lp = np.take_along_axis(raw, alt.reshape(n_s, -1), 1).reshape(alt.shape)  # (S, X, D, K)
    taken = np.clip(raw, -50, -0.01)[..., None]
    by_order = {
        "mean": 1 / (1 + np.exp(-(taken - np.clip(lp.mean(-1), -50, -0.01)))),
        "each": 1 / (1 + np.exp(-(taken - np.clip(lp, -50, -0.01).mean(-1)))),
    }
    for order, expected in by_order.items():
        w = tab_weight(model, grid, "paper", draws=3, k=5, alternatives_clamp=order)
        np.testing.assert_allclose(w, expected.mean(-1))
    assert not np.allclose(by_order["mean"], by_order["each"])  # the order matters here
    with pytest.raises(ValueError, match="alternatives_clamp must be"):
        tab_weight(model, grid, "paper", alternatives_clamp="max")


@pytest.mark.parametrize("expertise", [1.0, 0.0, -1.0])
def test_theorem_1s_weight_is_sound_and_every_bound_is_above_the_behaviours_value(expertise):
    cmdp, grid, model = _model(seed=3, expertise=expertise)
    rules = {"theorem": {"rule": "theorem"}, "box": {"rule": "box", "gap": 0.5}}
    res = compare_rules(cmdp, grid, 0.9, rules)
    assert res["max"]["theorem"].sound_share == 1.0  # Theorem 1
    v_beh = behaviour_value(model, 0.9)
    for rule in ("theorem", "box"):
        w = tab_weight(model, grid, **rules[rule])
        v = exact.causal_bound(model, 1.0, 0.9, "behaviour", weight=w)[0]
        assert (v >= v_beh - 1e-9).all()  # b >= R~ and max V >= T~ V, whatever w <= 1


def test_a_larger_constant_weight_gives_a_lower_bound():
    _, grid, model = _model(seed=4)
    lo, hi = (
        exact.causal_bound(
            model, 1.0, 0.9, "behaviour", weight=tab_weight(model, grid, "constant", level=c)
        )[0]
        for c in (0.8, 0.2)
    )
    assert (lo <= hi + 1e-12).all() and (lo < hi).any()


def test_an_unknown_tabular_rule_is_refused():
    _, grid, model = _model()
    with pytest.raises(ValueError, match="rule must be one of"):
        tab_weight(model, grid, "boxx")  # type: ignore[arg-type]


def test_the_fits_road_not_taken_is_theorem_1s_when_it_reaches_every_state():
    cmdp, grid, model = _model(seed=5)
    n_s, n_x = model.p_x.shape
    w = tab_weight(model, grid, "paper")
    everywhere = np.broadcast_to(np.arange(n_s), (n_s, n_x, 1, n_s))
    v_fit = fit_form_bound(model, w, everywhere, 1.0, 0.9)
    v_beh = exact.causal_bound(model, 1.0, 0.9, "behaviour", weight=w)[0]
    np.testing.assert_allclose(v_fit, v_beh, atol=1e-7)
    # sampled next states reach fewer: the mean of their maxima is at most max V
    alt = pushed_alternatives(model.p_x, grid, 0.1, 5, 4, seed=0)
    v_few = fit_form_bound(model, w, road_states(model, alt), 1.0, 0.9)
    assert (v_few <= v_beh + 1e-7).all() and (v_few < v_beh - 1e-3).any()


def test_pushed_alternatives_keep_their_distance_and_road_states_are_states():
    _, grid, model = _model(seed=6)
    alt = pushed_alternatives(model.p_x, grid, 0.3, 7, 3, seed=1)
    assert alt.shape == (*model.p_x.shape, 3, 7)
    dist = np.abs(grid[alt] - grid[None, :, None, None])
    at_end = np.isin(alt, [0, len(grid) - 1])
    assert ((dist >= 0.3 - 1e-9) | at_end).all()
    nxt = road_states(model, alt, seed=2)
    assert nxt.shape == (*model.p_x.shape, 3, 8) and nxt.min() >= 0
    assert nxt.max() < model.p_x.shape[0]


# ---- phase 2's early stop (CausalConfig.stop_tolerance), for the refits of issue 21 ----


def test_the_early_stop_measures_the_mean_bound_in_reward_units():
    cfg = CausalConfig(stop_tolerance=0.005, stop_window=1, gamma=0.99)
    rows = [{"mean_value": 1.0}, {"mean_value": 2.0}]
    assert not plateaued(rows, cfg, (0.0, 1.0))  # 1 -> 2 is 100% in normalised units
    assert plateaued(rows, cfg, (3.0, 1.0))  # 301 -> 302 in reward units: 0.33%
    assert not plateaued(rows, CausalConfig(stop_window=1), (3.0, 1.0))  # 0: never stops
    with pytest.raises(Exception, match="stop_window must be an integer > 0"):
        CausalConfig(stop_window=0)


def test_an_early_stopped_fit_resumes_to_the_same_stop_and_weights(tmp_path, monkeypatch):
    cfg = CausalConfig(model_epochs=1, value_epochs=12, stop_tolerance=1e6, stop_window=3, **SMALL)
    whole = fit_causal(_arrays(), cfg, tmp_path / "whole", progress=False)
    assert len(whole.history["phase2_value"]) == 4  # stopped once 3 epochs back existed
    _kill_at(monkeypatch, 2)
    with pytest.raises(KeyboardInterrupt):
        fit_causal(_arrays(), cfg, tmp_path / "cut", progress=False)
    monkeypatch.undo()
    resumed = fit_causal(_arrays(), cfg, tmp_path / "cut", progress=False)
    assert resumed.history["phase2_value"] == whole.history["phase2_value"]
    for k, w in whole.tensors.items():
        np.testing.assert_array_equal(resumed.tensors[k], w)


def test_the_committed_tabular_report_parses_into_complete_rows():
    """docs/results/propensity_rules_tabular.md: every row has every column (a '|' in a
    cell would split it), 3 forms x 3 behaviours x 3 spreads x 6 rules."""
    import importlib.util
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    spec = importlib.util.spec_from_file_location(
        "plot_propensity_rules", root / "benchmarks" / "plot_propensity_rules.py"
    )
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    tables = mod.read_tables((root / "docs/results/propensity_rules_tabular.md").read_text())
    assert set(tables) == {"behaviour", "fit", "max"}
    for rows in tables.values():
        assert len(rows) == 3 * 3 * 6
        assert all(0 <= float(r["p median"]) <= 1 for r in rows)


def test_a_fit_made_before_the_new_settings_resumes_and_a_changed_one_is_refused(tmp_path):
    """A config.json without propensity / stop_* (a fit from before they existed) reads
    them as their defaults, which keep the old behaviour; a changed value is refused."""
    import json

    from potentials.training import ConfigMismatch

    cfg = CausalConfig(model_epochs=1, value_epochs=1, **SMALL)
    first = fit_causal(_arrays(), cfg, tmp_path, progress=False)
    path = tmp_path / "config.json"
    old = json.loads(path.read_text())
    for key in ("propensity", "stop_tolerance", "stop_window"):
        del old[key]
    path.write_text(json.dumps(old))
    again = fit_causal(_arrays(), cfg, tmp_path, progress=False)  # resumes: nothing to do
    assert again.history == first.history
    with pytest.raises(ConfigMismatch, match="propensity"):
        fit_causal(
            _arrays(),
            CausalConfig(propensity="box", **{**SMALL}, model_epochs=1, value_epochs=1),
            tmp_path,
            progress=False,
        )
