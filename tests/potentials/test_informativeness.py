"""Informativeness of a potential (``potentials.informativeness``), its data
(``potentials.evaluation_data``) and the report's columns and doc
(``potentials.checkpoint_report``)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.stats import spearmanr

from confounded_envs.checkpoints import load_checkpoint, write_metadata
from confounded_envs.errors import UserError
from confounded_envs.registry import add_checkpoint_entry, load_registry, package_registry
from confounded_envs.testing import write_random_checkpoint
from potentials import checkpoint_report
from potentials.evaluation_data import (
    ROOT,
    eval_data,
    normalised_rtg,
    sample_data,
    steps_to_termination,
)
from potentials.informativeness import (
    AWAY_STEPS,
    away_from_falls,
    informativeness,
    propensity_record,
    spearman,
    verdict,
)

ID = "ConfoundedHopper-v5-mask2"
HOPPER_SAMPLE = ROOT / "tests" / "data" / "hopper_sample.npz"
HOPPER_DATA = [f"confounded/hopper/{lv}-v0" for lv in ("simple", "medium", "expert")]
NEVER = np.full(5, np.inf)


# --- the statistics on hand-made arrays


def test_tightness_is_zero_at_the_return_to_go_and_one_at_the_ceiling():
    g = np.array([-3.0, 0.0, 1.0, 4.0, 9.0])
    assert informativeness(g, g, 10.0, NEVER).tightness == pytest.approx(0.0)
    assert informativeness(np.full(5, 10.0), g, 10.0, NEVER).tightness == pytest.approx(1.0)
    half = informativeness((g + 10.0) / 2, g, 10.0, NEVER)
    assert half.tightness == pytest.approx(0.5)
    assert half.spread == pytest.approx(np.std((g + 10.0) / 2) / 10.0)
    no_ceiling = informativeness(g, g, None, NEVER)  # a learned reward: no tightness
    assert no_ceiling.tightness is None and no_ceiling.spread is None


def test_spearman_sign_ties_and_constant():
    g = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    assert spearman(g**3, g) == pytest.approx(1.0)
    assert spearman(-g, g) == pytest.approx(-1.0)
    tied = np.array([1.0, 1.0, 2.0, 5.0, 3.0])
    assert spearman(tied, g) == pytest.approx(spearmanr(tied, g)[0])
    assert np.isnan(spearman(np.ones(5), g))  # a constant potential ranks nothing
    assert np.isnan(informativeness(np.ones(5), g, 10.0, NEVER).spearman_away)


def test_away_from_falls_with_a_termination_at_a_known_step():
    # one episode of 30 steps that terminates, then a truncated one of 10
    tr = SimpleNamespace(
        episode=np.r_[np.zeros(30, int), np.ones(10, int)],
        terminated=np.r_[np.zeros(29, bool), True, np.zeros(10, bool)],
    )
    steps = steps_to_termination(tr)
    assert steps[0] == 30 and steps[29] == 1 and np.isinf(steps[30:]).all()
    away = away_from_falls(steps)
    assert AWAY_STEPS == 20
    assert away[:11].all() and not away[11:30].any() and away[30:].all()
    # phi follows G only near the fall: the correlation away from it is the one left
    g = np.r_[np.linspace(10, 0, 30), np.linspace(5, 4, 10)]
    phi = np.where(away, -g, g)
    stats = informativeness(phi, g, 20.0, steps)
    assert (stats.n_states, stats.n_away) == (40, 21)
    assert stats.spearman_away == pytest.approx(spearman(-g[away], g[away]))
    assert stats.spearman_away < 0


@pytest.mark.parametrize(
    "rho, tight, expected",
    [
        (0.3, 0.7, "informative"),
        (0.9, -0.5, "informative"),
        (0.2999, 0.5, "weak"),
        (0.3, 0.7001, "weak"),
        (0.1, 0.9, "weak"),
        (0.0999, 0.5, "near-trivial"),
        (0.8, 0.9001, "near-trivial"),
        (-0.6, 0.93, "near-trivial"),
        (float("nan"), 0.2, "near-trivial"),
    ],
)
def test_verdict_boundaries(rho, tight, expected):
    assert verdict(rho, tight) == expected


def test_propensity_record_quantiles_and_clamp_shares():
    p = np.linspace(0.0, 1.0, 101)
    hits = {
        "taken_at_min": 0,
        "taken_at_max": 10,
        "alternatives_at_min": 505,
        "alternatives_at_max": 0,
    }
    rec = propensity_record(p, hits, n_taken=101, n_alternatives=1010)
    assert rec["quantiles"]["0.05"] == pytest.approx(0.05) and rec["quantiles"]["0.5"] == 0.5
    assert rec["share_at_clamp"]["taken_at_max"] == pytest.approx(10 / 101)
    assert rec["share_at_clamp"]["alternatives_at_min"] == pytest.approx(0.5)
    assert rec["n_states"] == 101


def test_the_report_says_which_alternatives_the_clamp_shares_count():
    from potentials.checkpoint_report import Measured, _propensity_cells

    shares = {"taken_at_min": 0.0, "taken_at_max": 0.25, "alternatives_at_min": 0.0,
              "alternatives_at_max": 0.5}  # fmt: skip
    rec = {"quantiles": {"0.05": 0.4, "0.5": 0.5, "0.95": 0.6}, "share_at_clamp": shares}
    old = Measured("X", "causal", 1.0, rec)  # a record from before the option: each one
    assert _propensity_cells(old)[1] == "0.0% / 25.0%; 0.0% / 50.0%"
    new = Measured("X", "causal", 1.0, {**rec, "alternatives_clamp": "mean"})
    assert _propensity_cells(new)[1] == "0.0% / 25.0%; their mean 0.0% / 50.0%"


# --- the data


def _checkpoint(tmp_path, datasets=(), propensity=None, name="causal"):
    """A random causal checkpoint for ID with the given datasets; its weights path."""
    weights = write_random_checkpoint(tmp_path / ID / name)
    meta = load_checkpoint(weights).metadata
    meta.datasets = list(datasets)
    if propensity is not None:
        meta.metrics = {"propensity": propensity}
    write_metadata(weights, meta)
    return weights


def _registry(tmp_path, **kw):
    reg = tmp_path / "reg.yaml"
    add_checkpoint_entry(reg, ID, "causal", _checkpoint(tmp_path, **kw))
    return load_registry(reg)


def test_sample_data_normalises_the_return_to_go_as_the_fit_does(tmp_path):
    meta = load_checkpoint(_checkpoint(tmp_path, HOPPER_DATA)).metadata
    meta.reward_normalisation = {"mean": 2.0, "std": 0.5}
    data = eval_data(meta, "sample")
    assert data is not None and data.kind == "sample" and not data.exact_terminations
    raw = np.load(HOPPER_SAMPLE)
    rem = raw["remaining"]
    # G of (r - 2) / 0.5 = (G_raw - 2 * sum_{k < remaining} 0.99^k) / 0.5
    expected = (raw["rtg"] - 2.0 * sum(0.99**k * (k < rem) for k in range(1000))) / 0.5
    np.testing.assert_allclose(data.rtg, expected, rtol=1e-9)
    assert data.obs.shape == (5000, 10) and (data.steps_to_termination == rem).all()


def test_a_sample_recording_terminations_uses_them(tmp_path):
    meta = load_checkpoint(_checkpoint(tmp_path, HOPPER_DATA)).metadata
    raw = dict(np.load(HOPPER_SAMPLE))
    raw["terminated_end"] = np.arange(5000) % 2 == 0
    np.savez(tmp_path / "s.npz", **raw)
    data = sample_data(meta, tmp_path / "s.npz")
    assert data is not None and data.exact_terminations
    assert np.isinf(data.steps_to_termination[1::2]).all()
    assert (data.steps_to_termination[::2] == raw["remaining"][::2]).all()


def test_minari_data_marks_terminations_and_draws_states(tiny_dataset, tmp_path):
    meta = load_checkpoint(_checkpoint(tmp_path, [tiny_dataset])).metadata
    data = eval_data(meta, "auto")  # the dataset is local: auto takes it
    assert data is not None and data.kind == "minari" and data.exact_terminations
    from potentials.transitions import load_transitions

    tr = load_transitions([tiny_dataset], ID)
    np.testing.assert_allclose(data.rtg, normalised_rtg(tr, 0.0, 1.0, 0.99))
    ends = np.r_[tr.episode[1:] != tr.episode[:-1], True]
    assert tr.terminated[ends].any() and not tr.terminated[ends].all()  # both kinds of end
    assert np.isinf(data.steps_to_termination).any() and (data.steps_to_termination == 1).any()
    drawn = eval_data(meta, "minari", max_states=100)
    assert drawn is not None and len(drawn.rtg) == 100 and set(drawn.rtg) <= set(data.rtg)


# --- the report


def test_no_data_prints_the_metadata_columns(tmp_path):
    rec = propensity_record(
        np.linspace(0.2, 0.8, 11),
        dict.fromkeys(
            ["taken_at_min", "taken_at_max", "alternatives_at_min", "alternatives_at_max"], 1
        ),
        11,
        55,
    )
    reg = _registry(tmp_path, propensity=rec)  # no datasets: no sample is its data
    for data in ("auto", "sample", "none"):
        row = _report_row(checkpoint_report.report(reg, data))
        assert row.count("no data") == 6, row
        assert "0.23 / 0.50 / 0.77" in row and "9.1% / 9.1%; 1.8% / 1.8%" in row
    assert "0 informative, 0 weak, 0 near-trivial, 1 no data" in checkpoint_report.report(reg)


def test_a_sample_of_its_datasets_fills_the_data_columns(tmp_path):
    reg = _registry(tmp_path, datasets=HOPPER_DATA)
    row = _report_row(checkpoint_report.report(reg, "sample"))
    assert "no data" not in row and "sample: 5,000 (4,566)" in row and "not recorded" in row


def _report_row(text: str) -> str:
    """The causal row of the informativeness table (the section before "Causal bounds")."""
    section = text.split("## Causal bounds")[0]
    (row,) = [ln for ln in section.splitlines() if ln.startswith(f"| `{ID}` | causal | ")]
    return row


def test_unknown_data_source_is_one_line(capsys):
    with pytest.raises(SystemExit) as e:  # argparse's exit: 2, one line
        checkpoint_report.main(["--data", "everything"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "invalid choice: 'everything'" in err
    assert "auto" in err and "sample" in err
    meta = load_checkpoint(package_registry().checkpoints[(ID, "causal")].path).metadata
    with pytest.raises(UserError, match="unknown data source 'everything'; use one of auto"):
        eval_data(meta, "everything")


def test_missing_minari_dataset_is_one_line_with_the_collect_command(minari_tmp, capsys):
    assert checkpoint_report.main(["--data", "minari"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "confounded/ant/simple-v0" in err and str(minari_tmp) in err
    assert "python -m potentials.collect --task Ant-v5" in err


def test_sample_of_the_wrong_observation_size_is_one_line(tmp_path, capsys):
    meta = load_checkpoint(_checkpoint(tmp_path, HOPPER_DATA)).metadata
    raw = dict(np.load(HOPPER_SAMPLE))
    raw["obs"] = raw["obs"][:, :9]
    np.savez(tmp_path / "short.npz", **raw)
    with pytest.raises(UserError, match=r"short.npz has observations of shape \(9,\) but "
                       r".*expects \(11,\).*make_test_sample.py --task Hopper-v5"):  # fmt: skip
        sample_data(meta, tmp_path / "short.npz")


def test_minari_dataset_of_another_task_names_its_path_and_the_collect_command(
    tiny_dataset, tmp_path
):
    weights = write_random_checkpoint(
        tmp_path / "w", env_id="ConfoundedWalker2d-v5-mask6", obs_dim=16
    )
    meta = load_checkpoint(weights).metadata
    meta.datasets = [tiny_dataset]
    with pytest.raises(UserError, match=r"tiny-v0.*\(17,\) full observations.*potentials.collect"):
        eval_data(meta, "minari")


def test_checkpoints_doc_is_the_report_on_the_committed_samples():
    """docs/checkpoints.md, informativeness section included (all 48 checkpoints: ~10 s)."""
    doc = Path(__file__).parents[2] / "docs" / "checkpoints.md"
    assert doc.read_text() == checkpoint_report.report(package_registry(), "sample"), (
        f"docs/checkpoints.md is stale: run {checkpoint_report.DOC_COMMAND}"
    )
