"""Reference scores in registry.yaml: parsed and checked, written without losing a line."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import yaml

from confounded_envs.benchmark.refscores import registry_ref_scores
from confounded_envs.registry import PACKAGE_DIR, RegistryError, load_registry

ROOT = Path(__file__).parents[2]
spec = importlib.util.spec_from_file_location(
    "reference_scores", ROOT / "benchmarks" / "reference_scores.py"
)
refs_script = importlib.util.module_from_spec(spec)
spec.loader.exec_module(refs_script)


def _entry(policy: str, score: float) -> list[str]:
    return refs_script.entry_yaml(policy, score, "cmd --x", "100 episodes", "2026-12-18")


def _write(tmp_path, text: str) -> Path:
    p = tmp_path / "registry.yaml"
    p.write_text(text)
    return p


def test_set_ref_score_adds_replaces_and_keeps_every_other_line(tmp_path):
    text = (PACKAGE_DIR / "registry.yaml").read_text()
    stripped = refs_script.set_ref_score(text, "Walker2d-v5", "random", _entry("random", 1.5))
    once = refs_script.set_ref_score(stripped, "Walker2d-v5", "sac", _entry("sac", 900.0))
    twice = refs_script.set_ref_score(once, "Walker2d-v5", "random", _entry("random", -2.25))
    reg = load_registry(_write(tmp_path, twice))
    walker = reg.tasks["Walker2d-v5"].ref_scores
    assert (walker["random"].score, walker["sac"].score) == (-2.25, 900.0)
    assert walker["random"].command == "cmd --x" and walker["random"].budget == "100 episodes"
    # Everything else is as it was: comments, other tasks, the checkpoints.
    comments = [ln for ln in text.splitlines() if ln.lstrip().startswith("#")]
    assert [ln for ln in twice.splitlines() if ln.lstrip().startswith("#")] == comments
    before, after = yaml.safe_load(text), yaml.safe_load(twice)
    after["tasks"]["Walker2d-v5"].pop("ref_scores")
    before["tasks"]["Walker2d-v5"].pop("ref_scores", None)
    assert after == before


def test_registry_pairs_random_and_sac_and_says_what_is_missing(tmp_path):
    text = (PACKAGE_DIR / "registry.yaml").read_text()
    for policy, score in (("random", 10.0), ("sac", 1010.0)):
        text = refs_script.set_ref_score(text, "Hopper-v5", policy, _entry(policy, score))
    text = refs_script.set_ref_score(text, "Ant-v5", "random", _entry("random", -50.0))
    refs, missing = registry_ref_scores(load_registry(_write(tmp_path, text)))
    assert refs["Hopper-v5"] == (10.0, 1010.0) and "Ant-v5" not in refs
    assert missing["Ant-v5"] == "registry.yaml has no sac reference score for Ant-v5"


@pytest.mark.parametrize(
    "block, match",
    [
        ("    ref_scores:\n      expert: {score: 1, command: c, date: d}\n", "is not a reference"),
        ("    ref_scores:\n      random: {command: c, date: d}\n", r"random lacks 'score:'"),
        ("    ref_scores:\n      random: {score: .nan, command: c, date: d}\n", "must be finite"),
    ],
)
def test_bad_reference_scores_name_the_entry(tmp_path, block, match):
    text = (PACKAGE_DIR / "registry.yaml").read_text()
    text = text.replace("  HalfCheetah-v5:\n", block + "  HalfCheetah-v5:\n", 1)
    with pytest.raises(RegistryError, match=r"tasks\.Hopper-v5\.ref_scores.*" + match):
        load_registry(_write(tmp_path, text))


def test_sac_reference_is_the_mean_final_window_of_the_finished_full_runs(tmp_path):
    from confounded_envs.benchmark.results import ResultWriter

    for seed, level in enumerate((100.0, 300.0)):
        w = ResultWriter(tmp_path, "Hopper-v5", "full", seed)
        for i in range(1, 11):  # 10 evaluations: the final window is the last one
            w.write_eval(i * 100, [level if i == 10 else 0.0])
        w.mark_done(1000)
    unfinished = ResultWriter(tmp_path, "Hopper-v5", "full", 2)
    unfinished.write_eval(100, [5000.0])
    assert refs_script.sac_return(tmp_path, "Hopper-v5", 1000) == (200.0, 2)
    with pytest.raises(SystemExit, match="no finished full-state run of Walker2d-v5"):
        refs_script.sac_return(tmp_path, "Walker2d-v5", 1000)
