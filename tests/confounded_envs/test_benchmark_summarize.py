"""``summarize`` against hand-made eval.csv files whose statistics are known by hand."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import types

import numpy as np
import pandas as pd
import pytest

from confounded_envs.benchmark import ResultWriter
from confounded_envs.benchmark.cli import main
from confounded_envs.benchmark.stats import _aggregates, rliable_interval
from confounded_envs.benchmark.summarize import (
    SummaryOptions,
    load_evals,
    load_ref_scores,
    ref_scores_from_minari,
    seed_stats,
    summarize,
)
from confounded_envs.errors import UserError

HOP, WALK = "ConfoundedHopper-v5-mask2", "ConfoundedWalker2d-v5-mask8"
FAST = SummaryOptions(reps=300)


def _write(root, env, method, seed, returns, every=100):
    w = ResultWriter(root, env, method, seed)
    for i, r in enumerate(returns, start=1):
        w.write_eval(i * every, [r, r])


@pytest.fixture
def tree(tmp_path):
    """Constant runs: every seed's best = final = its constant.

    Hopper: baseline 100 on all 4 seeds, causal 100, 200, 300, 400 -> normalised 1, 2, 3, 4.
    Walker: baseline 10, causal 5 -> normalised 0.5 on all 4 seeds.
    Full state (under the base task Hopper-v5): 500.
    """
    for seed in range(4):
        _write(tmp_path, HOP, "none", seed, [100.0] * 3)
        _write(tmp_path, HOP, "causal", seed, [100.0 * (seed + 1)] * 3)
        _write(tmp_path, WALK, "none", seed, [10.0] * 3)
        _write(tmp_path, WALK, "causal", seed, [5.0] * 3)
        _write(tmp_path, "Hopper-v5", "full", seed, [500.0] * 3)
    return tmp_path


def _agg(summary, kind, method):
    a = summary.aggregates
    return a[(a["score"] == kind) & (a["method"] == method)].iloc[0]


def test_means_and_normalised_aggregates(tree):
    s = summarize(tree, opts=FAST, plots=False)
    env = s.per_env.set_index(["env", "method"])
    assert env.at[(HOP, "causal"), "best_mean"] == pytest.approx(250.0)
    # The sample std (ddof=1): sqrt((150^2 + 50^2 + 50^2 + 150^2) / 3).
    assert env.at[(HOP, "causal"), "best_std"] == pytest.approx(np.sqrt(50_000 / 3))
    assert env.at[(HOP, "causal"), "final_mean"] == pytest.approx(250.0)
    assert env.at[(WALK, "none"), "best_mean"] == pytest.approx(10.0)
    # The full-state runs of Hopper-v5 appear in the row of its confounded env only.
    assert env.at[(HOP, "full"), "best_mean"] == 500.0 and (WALK, "full") not in env.index

    causal = _agg(s, "norm_best", "causal")
    # Per-env means 2.5 and 0.5; IQM of (0.5 x4, 1, 2, 3, 4) keeps 0.5, 0.5, 1, 2.
    assert causal["mean"] == pytest.approx(1.5)
    assert causal["median"] == pytest.approx(1.5)
    assert causal["iqm"] == pytest.approx(1.0)
    assert causal["mean_lo"] <= causal["mean"] <= causal["mean_hi"]
    base = _agg(s, "norm_best", "none")
    assert (base["iqm"], base["iqm_lo"], base["iqm_hi"]) == pytest.approx((1.0, 1.0, 1.0))
    assert _agg(s, "norm_best", "full")["mean"] == pytest.approx(5.0)


def test_the_aggregate_intervals_are_the_bootstrap_quantiles_worked_out():
    # The tree's causal scores: resampled within each env, Walker's 0.5 x4 stays; Hopper's
    # mean is that of 4 draws S/4 from {1, 2, 3, 4}. P(S <= 5) = 5/256 < 2.5% <
    # P(S <= 6) = 15/256, so the mean's bounds are (6/4 + 0.5)/2 = 1.0 and, by symmetry,
    # (14/4 + 0.5)/2 = 2.0. The IQM keeps 0.5, 0.5 and Hopper's two smallest draws
    # h1 + h2: P(h1 + h2 = 2) = 0.26 and P(h1 + h2 >= 7) = 5/256 < 2.5% < P(>= 6) =
    # 20/256, so (1 + 2)/4 and (1 + 6)/4. The median's bounds are the mean's.
    per_env = [np.array([1.0, 2.0, 3.0, 4.0]), np.full(4, 0.5)]
    ci = rliable_interval(per_env, _aggregates, 2000, 0.95, seed=0)
    np.testing.assert_allclose(ci, [[1.0, 1.0, 0.75], [2.0, 2.0, 1.75]])
    # Seeded (rliable resamples from numpy's global stream, whatever its random_state):
    # on continuous scores, the same interval whatever that stream was before, and the
    # caller's stream left where it was.
    rng = np.random.default_rng(0)
    scores = [rng.normal(size=6), rng.normal(size=6)]
    np.random.seed(1)
    first = rliable_interval(scores, _aggregates, 300, 0.95, seed=1)
    np.random.seed(2)
    state = np.random.get_state()
    np.testing.assert_array_equal(first, rliable_interval(scores, _aggregates, 300, 0.95, seed=1))
    after = np.random.random()
    np.random.set_state(state)
    assert after == np.random.random()


def test_iqm_of_four_seeds_is_the_mean_of_the_middle_two(tmp_path):
    for seed, score in enumerate([1.0, 2.0, 3.0, 4.0]):
        _write(tmp_path, HOP, "none", seed, [2.5])  # baseline mean 2.5 ...
        _write(tmp_path, HOP, "causal", seed, [2.5 * score])  # ... so causal scores 1, 2, 3, 4
    s = summarize(tmp_path, opts=SummaryOptions(ci=False), plots=False)
    row = _agg(s, "norm_best", "causal")
    assert (row["mean"], row["median"], row["iqm"]) == pytest.approx((2.5, 2.5, 2.5))
    assert np.isnan(row["iqm_lo"])


def test_best_is_the_max_of_the_rolling_mean_and_final_the_last_eval(tmp_path):
    _write(tmp_path, HOP, "none", 0, [0.0, 10.0, 0.0, 10.0, 30.0, 0.0])
    st = seed_stats(load_evals(tmp_path), window=2).iloc[0]
    # Rolling means of 2: 5, 5, 5, 20, 15 -> best 20, at the window ending at step 500.
    assert (st["best"], st["final"], st["steps_to_best"]) == (20.0, 0.0, 500)
    # Fewer evaluations than the window: the mean of the whole run.
    assert seed_stats(load_evals(tmp_path), window=10).iloc[0]["best"] == pytest.approx(50 / 6)


def test_max_steps_scores_the_runs_as_they_were_at_that_budget(tmp_path):
    _write(tmp_path, HOP, "none", 0, [0.0, 10.0, 0.0, 10.0, 30.0, 0.0])
    s = summarize(tmp_path, opts=SummaryOptions(window=2, ci=False, max_steps=400), plots=False)
    # Steps 100-400 only: rolling means 5, 5, 5 -> best 5 (first reached at 200), final 10.
    st = s.per_seed.iloc[0]
    assert (st["best"], st["final"], st["steps_to_best"]) == (5.0, 10.0, 200)
    assert "up to step 400" in s.markdown
    with pytest.raises(ValueError, match="--max-steps 50"):
        summarize(tmp_path, opts=SummaryOptions(ci=False, max_steps=50), plots=False)


def test_budget_trend_scores_the_runs_at_each_budget(tmp_path):
    for seed in range(2):
        _write(tmp_path, HOP, "none", seed, [100.0, 200.0, 300.0, 400.0])
        _write(tmp_path, HOP, "causal", seed, [200.0 * (seed + 1)] * 4)
    opts = SummaryOptions(window=1, ci=False, budgets=(400, 200, 50))
    s = summarize(tmp_path, opts=opts, plots=False)
    trend = pd.read_csv(tmp_path / "budgets.csv").set_index(["budget", "method"])
    # Budget 200: baseline best 200; causal 200 and 400 -> normalised 1 and 2, mean 1.5.
    assert trend.at[(200, "none"), "best_mean"] == 200.0
    assert trend.at[(200, "causal"), "best_std"] == pytest.approx(100.0 * np.sqrt(2))  # ddof=1
    assert trend.at[(200, "causal"), "norm_mean"] == pytest.approx(1.5)
    # Budget 400: baseline best 400 -> causal 0.5 and 1, mean 0.75.
    assert trend.at[(400, "causal"), "norm_mean"] == pytest.approx(0.75)
    assert trend.at[(400, "none"), "norm_mean"] == pytest.approx(1.0)
    assert 50 not in trend.index.get_level_values("budget")  # no evaluation by then
    assert "## Budget trend" in s.markdown and "| 400 | 400 ± 0 | 300 ± 141 |" in s.markdown
    assert "| 200 | 1.00 | 1.50 |" in s.markdown


def test_cli_rejects_bad_budgets(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["summarize", str(tmp_path), "--budgets", "30k"])
    assert "whole step counts" in capsys.readouterr().err


def test_d4rl_scores_and_reference_files(tree, tmp_path_factory):
    ref = tmp_path_factory.mktemp("ref") / "ref.json"
    ref.write_text(
        json.dumps(
            {
                "Hopper-v5": {"min": 0, "max": 1000},
                WALK: {"ref_min_score": 0.0, "ref_max_score": 20.0},
            }
        )
    )
    refs = load_ref_scores(ref)
    assert refs == {"Hopper-v5": (0.0, 1000.0), WALK: (0.0, 20.0)}
    s = summarize(tree, opts=SummaryOptions(ci=False, ref_scores=refs), plots=False)
    env = s.per_env.set_index(["env", "method"])
    assert env.at[(HOP, "causal"), "d4rl_best_mean"] == pytest.approx(25.0)  # by base task
    assert env.at[(WALK, "causal"), "d4rl_best_mean"] == pytest.approx(25.0)  # by env ID
    assert _agg(s, "d4rl_best", "causal")["mean"] == pytest.approx(25.0)
    assert "D4RL" in s.markdown


def test_reference_scores_from_a_minari_dataset(monkeypatch):
    ds = types.SimpleNamespace(
        storage=types.SimpleNamespace(metadata={"ref_min_score": -5.0, "ref_max_score": 95.0}),
        env_spec=types.SimpleNamespace(id="Hopper-v5"),
    )
    fake = types.SimpleNamespace(load_dataset=lambda dataset_id: ds)
    monkeypatch.setitem(sys.modules, "minari", fake)
    assert ref_scores_from_minari("confounded/hopper/expert-v0") == {"Hopper-v5": (-5.0, 95.0)}
    assert ref_scores_from_minari(f"{HOP}=confounded/hopper/expert-v0") == {HOP: (-5.0, 95.0)}
    monkeypatch.setitem(sys.modules, "minari", None)
    with pytest.raises(ImportError, match="--ref-scores"):
        ref_scores_from_minari("x")


def test_reference_scores_from_a_real_local_minari_dataset(request):
    """The datasets of ``potentials.collect`` record ref scores and the base task's env spec."""
    pytest.importorskip("minari")
    pytest.importorskip("potentials.collect")
    try:
        dataset_id = request.getfixturevalue("tiny_dataset")
    except pytest.FixtureLookupError:
        pytest.skip("no tiny_dataset fixture in this checkout")
    import minari

    dataset = minari.load_dataset(dataset_id)
    meta = dataset.storage.metadata
    expected = (meta["ref_min_score"], meta["ref_max_score"])
    assert ref_scores_from_minari(dataset_id) == {"Hopper-v5": pytest.approx(expected)}
    # One level here, so the best level's mean return is this dataset's, episode by episode.
    returns = [float(np.sum(ep.rewards)) for ep in dataset.iterate_episodes()]
    assert meta["ref_max_score"] == pytest.approx(np.mean(returns), rel=1e-9)


def test_confidence_intervals_need_rliable(tree, monkeypatch):
    monkeypatch.setitem(sys.modules, "rliable", None)
    with pytest.raises(ImportError, match=r"confounded-envs\[benchmark\].*--no-ci"):
        summarize(tree, opts=FAST, plots=False)
    assert not summarize(tree, opts=SummaryOptions(ci=False), plots=False).aggregates.empty


def test_cli_writes_tables_and_plots_and_includes_other_algorithms(tree, capsys):
    _write(tree, HOP, "my_algo", 0, [50.0, 150.0])  # brought by a user via ResultWriter
    assert main(["summarize", str(tree), "--reps", "200", "--budgets", "200,300"]) == 0
    out = capsys.readouterr().out
    assert "250 ± 129" in out and "my_algo" in out and "Causal PBRS" in out
    assert "## Budget trend" in out
    for name in (
        "summary.md",
        "budgets.csv",
        "per_seed.csv",
        "per_env.csv",
        "aggregates.csv",
        "aggregates.png",
        f"curves_{HOP}.png",
        f"curves_{WALK}.png",
    ):
        assert (tree / name).is_file(), name
    per_seed = pd.read_csv(tree / "per_seed.csv")
    assert {"best", "final", "steps_to_best", "norm_best", "norm_final"} <= set(per_seed)


def test_one_seed_cells_say_n_1_instead_of_a_zero_spread(tmp_path):
    _write(tmp_path, HOP, "none", 0, [100.0, 100.0])
    _write(tmp_path, HOP, "none", 1, [300.0, 300.0])
    _write(tmp_path, HOP, "causal", 0, [400.0, 400.0])  # one seed
    s = summarize(tmp_path, opts=SummaryOptions(reps=200, budgets=(200,)), plots=False)
    md = s.markdown
    assert f"| {HOP} | 200 ± 141 | 400 (n=1) |" in md  # best and final tables (ddof=1)
    assert "| 200 | 200 ± 141 | 400 (n=1) |" in md  # budget trend
    assert "400 ± 0" not in md and "(n=2)" not in md  # 2 seeds: the usual count, unmarked
    causal = _agg(s, "norm_best", "causal")
    assert causal["mean"] == pytest.approx(2.0)
    assert np.isnan(causal["mean_lo"]) and np.isnan(causal["iqm_hi"])  # no zero-width CI
    assert "| Mean | 1.00 [" in md and "| 2.00 (n=1) |" in md


def test_one_seed_per_env_across_envs_gives_no_interval(tmp_path):
    for env in (HOP, WALK):
        _write(tmp_path, env, "none", 0, [10.0])
        _write(tmp_path, env, "causal", 0, [20.0])
    s = summarize(tmp_path, opts=SummaryOptions(reps=200), plots=False)
    assert "| Mean | 1.00 (n=1 per env) | 2.00 (n=1 per env) |" in s.markdown
    aggregates = s.markdown.split("## Best return normalised")[1].split("## Comparisons")[0]
    assert "[" not in aggregates


def test_the_caption_says_when_runs_are_shorter_than_the_window(tmp_path):
    _write(tmp_path, HOP, "none", 0, [1.0, 2.0, 3.0])
    _write(tmp_path, HOP, "none", 1, [1.0] * 12)
    long = summarize(tmp_path, opts=SummaryOptions(ci=False), plots=False).markdown
    assert (
        "1 of 2 runs have fewer than 10 evaluations: their best is the mean of all their "
        "evaluations"
    ) in long
    short = summarize(tmp_path, opts=SummaryOptions(window=3, ci=False), plots=False).markdown
    assert "fewer than" not in short


def test_summary_options_refuse_meaningless_values():
    with pytest.raises(UserError, match="window"):
        SummaryOptions(window=0)
    with pytest.raises(UserError, match=r"confidence must be in \(0, 1\)"):
        SummaryOptions(confidence=1.0)


def test_the_split_modules_keep_the_old_import_paths():
    from confounded_envs.benchmark import config, markdown, refscores, stats
    from confounded_envs.benchmark import summarize as sm

    assert sm.SummaryOptions is config.SummaryOptions
    assert sm.DISPLAY is config.DISPLAY and sm.order_methods is config.order_methods
    assert sm.place_full_runs is stats.place_full_runs and sm.aggregate is stats.aggregate
    assert sm.normalise is refscores.normalise and sm.load_ref_scores is refscores.load_ref_scores
    assert sm.to_markdown is markdown.to_markdown
    assert config.order_methods(["mine", "causal", "none", "full"]) == [
        "full",
        "none",
        "causal",
        "mine",
    ]


def test_plots_do_not_import_summarize():
    code = (
        "import sys, confounded_envs.benchmark.plots; "
        "assert 'confounded_envs.benchmark.summarize' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_registry_reference_scores_by_default_and_why_an_env_has_none(tree, capsys):
    from confounded_envs.benchmark.cli import main as cli_main

    assert cli_main(["summarize", str(tree), "--no-ci", "--no-plots"]) == 0
    md = (tree / "summary.md").read_text()
    section = md.split("## D4RL-normalised best return per env")[1].split("\n## ")[0]
    # The registry has no full-state SAC references yet: raw returns, with the reason.
    assert "raw returns only" in section
    assert re.search(rf"`{HOP}`: registry.yaml has no (random and )?sac reference", section)
    capsys.readouterr()


def test_given_reference_scores_win_and_the_caption_names_them(tree, tmp_path_factory):
    from confounded_envs.benchmark.cli import main as cli_main

    ref = tmp_path_factory.mktemp("ref") / "ref.json"
    ref.write_text(json.dumps({"Hopper-v5": {"min": 0, "max": 1000}}))
    assert (
        cli_main(["summarize", str(tree), "--no-ci", "--no-plots", "--ref-scores", str(ref)]) == 0
    )
    md = (tree / "summary.md").read_text()
    section = md.split("## D4RL-normalised best return per env")[1].split("\n## ")[0]
    assert f"with min and max from --ref-scores {ref}." in section
    assert f"`{WALK}`: {WALK} is not in --ref-scores {ref}" in section  # raw returns there
    assert "| 25.0" in section  # Hopper's causal: 100 * 250 / 1000
