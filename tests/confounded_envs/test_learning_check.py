"""``benchmarks/learning_check.py``: the committed plan applied to hand-made run trees."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import pytest

from confounded_envs.benchmark import ResultWriter

SCRIPT = Path(__file__).parents[2] / "benchmarks" / "learning_check.py"
PLAN = Path(__file__).parents[2] / "docs" / "results" / "plan_learning_check.yaml"
REF, GATED, BESIDE = "sb3", "batched-fp32", "batched-fp32-pf2"


@pytest.fixture(scope="module")
def lc():
    spec = importlib.util.spec_from_file_location("learning_check", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["learning_check"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    yield module
    del sys.modules["learning_check"]


def _run(root, variant, seed, value, steps=100_000):
    """A constant-return run: its AUC and final-window mean are both ``value``."""
    w = ResultWriter(root / variant, "Hopper-v5", "full", seed)
    for t in range(4000, steps + 1, 4000):
        w.write_eval(t, [value])


def _runs(root, variant, values, first_seed=0):
    for i, v in enumerate(values):
        _run(root, variant, first_seed + i, float(v))


def _check(lc, root, tmp_path):
    out = tmp_path / "report" / "learning_check.md"
    assert lc.main(["--root", str(root), "--out", str(out)]) == 0
    return out.read_text()


def _verdict(lc, root):
    plan = lc.load_check_plan(PLAN, root)
    runs = lc.load_runs(plan)
    return lc.verdict(plan, runs, lc.per_seed_scores(plan, runs), GATED)


def test_the_committed_plan_reads_as_its_rule_says(lc):
    plan = lc.load_check_plan(PLAN, Path("/x"))
    assert plan.stage1 == (0, 1, 2, 3, 4) and plan.stage2 == tuple(range(10))
    assert (plan.budget, plan.every, plan.ratio_min, plan.p_min) == (100_000, 4000, 0.9, 0.1)
    assert plan.reference == REF and plan.gated == (GATED,)
    assert plan.variants[GATED] == Path("/x") / GATED
    default = lc.load_check_plan(PLAN, None).variants[REF]
    assert default == Path("~/.cache/confounded-envs/learning_check/sb3").expanduser()


def test_pass_at_stage_1(lc, tmp_path):
    root = tmp_path / "runs"
    _runs(root, REF, range(100, 105))
    _runs(root, GATED, range(200, 205))  # every batched seed above every sb3 seed
    _runs(root, BESIDE, range(100, 105))  # the same as sb3
    line, outs, missing = _verdict(lc, root)
    assert line == "pass at stage 1: batched becomes the default engine" and not missing
    auc = outs[0].rows[0]
    # The observed split is the largest of the 252: "below" holds for all of them.
    assert auc["p"] == pytest.approx(1.0) and auc["exact"] and auc["splits"] == 252
    assert auc["ratio"] == pytest.approx(202 / 102)
    md = _check(lc, root, tmp_path)
    assert "**Verdict: pass at stage 1: batched becomes the default engine.**" in md
    assert "| mean ± std | 102 ± 2 | 202 ± 2 | 102 ± 2 | 202 ± 2 |" in md  # std of 0..4: 1.58
    assert f"## {BESIDE} against sb3 (reported beside)" in md and "would pass" in md
    # Every bootstrap difference is above 0: no deficit left open, and no second stage.
    assert "It does not show that they learn alike." in md and "second chance" not in md
    assert (tmp_path / "report" / "learning_check.png").is_file()


def test_fail_at_stage_1_asks_for_stage_2(lc, tmp_path):
    root = tmp_path / "runs"
    # sb3 (0, 0, 0, 0, 1000), mean 200; batched 170 x 5: ratio 0.85 < 0.9. A split's
    # difference is <= the observed -30 iff the 1000 is not in the batched group:
    # p = 1/2 > 0.1, so only the ratio fails.
    _runs(root, REF, [0, 0, 0, 0, 1000])
    _runs(root, GATED, [170] * 5)
    line, outs, missing = _verdict(lc, root)
    assert line == "fail at stage 1 -> stage 2 needed (seeds 0-9)"
    auc = outs[0].rows[0]
    assert auc["ratio"] == pytest.approx(0.85) and auc["p"] == pytest.approx(0.5)
    assert not auc["pass"]
    assert missing == [f"{REF}: seeds 5-9 have no runs", f"{GATED}: seeds 5-9 have no runs"]
    md = _check(lc, root, tmp_path)
    assert "fail at stage 1 -> stage 2 needed" in md and "- sb3: seeds 5-9 have no runs" in md


def test_stage_2_pass_and_fail(lc, tmp_path):
    root = tmp_path / "runs"
    _runs(root, REF, [0, 0, 0, 0, 1000, 0, 0, 0, 0, 0])
    _runs(root, GATED, [170] * 10)
    line, outs, _ = _verdict(lc, root)
    assert line == "pass at stage 2: batched becomes the default engine"
    # Ratio 170 / 100. Difference <= the observed 70 iff the batched group's sum <= 1700:
    # always without the 1000 (p 1/2), and with it when at most 4 of its other 9 members
    # are 170s (hypergeometric: 10 of the 19 others are 170s, 9 of them zeros).
    with_1000 = sum(math.comb(10, k) * math.comb(9, 9 - k) for k in range(5)) / math.comb(19, 9)
    stage2 = outs[1].rows[0]
    assert stage2["p"] == pytest.approx(0.5 + 0.5 * with_1000)  # 0.7070
    assert stage2["splits"] == math.comb(20, 10) and stage2["ratio"] == pytest.approx(1.7)
    # A resample with the 1000 twice puts sb3 above batched: the CI leaves a deficit open.
    assert stage2["lo"] < 0
    md = _check(lc, root, tmp_path)
    deficit = f"{-stage2['lo'] / stage2['ref_mean']:.0%} on auc"
    assert f"the 95% CIs leave open a deficit of up to {deficit}" in md
    assert "a variant that fails stage 1 has a second chance" in md

    low = tmp_path / "low"
    _runs(low, REF, range(200, 210))
    _runs(low, GATED, range(100, 110))  # every batched seed below every sb3 seed
    line, outs, _ = _verdict(lc, low)
    assert line == "fail at stage 2: sb3 stays the default engine"
    assert outs[1].rows[1]["p"] == pytest.approx(1 / math.comb(20, 10))  # final window


def test_no_verdict_until_every_gated_run_reaches_the_budget(lc, tmp_path):
    root = tmp_path / "runs"
    _runs(root, REF, [100, 100, 100])
    _run(root, REF, 3, 100.0, steps=52_000)
    _runs(root, REF, [100], first_seed=4)
    _runs(root, GATED, [100] * 4)
    line, outs, missing = _verdict(lc, root)
    assert line.startswith("incomplete: no verdict") and not outs
    assert missing == [f"{REF} seed 3: at 52,000 of 100,000 steps", f"{GATED}: seed 4 has no run"]
    md = _check(lc, root, tmp_path)
    assert "- sb3 seed 3: at 52,000 of 100,000 steps" in md and "Ratio of means" not in md
    assert f"- {BESIDE}: no runs (seeds 0-4)" in md


def test_a_bad_plan_is_one_error_line(lc, tmp_path, capsys):
    bad = tmp_path / "plan.yaml"
    bad.write_text("task: Hopper-v5\nseeds: [0, 1\n")
    assert lc.main(["--plan", str(bad), "--out", str(tmp_path / "x.md")]) == 2
    assert f"error: {bad}: cannot read the plan" in capsys.readouterr().err


def _config(root, variant, seed, **changes):
    config = {"engine": "batched", "engine_applied": {"precision_applied": "fp32"},
              "sac": {"batch_size": 512, "policy_frequency": 1}, "eval_every": 4000,
              "eval_episodes": 10, "frame_stack": 4, "max_episode_steps": None,
              "snapshot_every": 10_000}  # fmt: skip
    if variant == REF:
        config.update(engine="sb3", engine_applied={}, snapshot_every=25_000)
    if variant == BESIDE:
        config["sac"] = {"batch_size": 512, "policy_frequency": 2}
    config.update(changes)
    (root / variant / "Hopper-v5" / "full" / f"seed{seed}" / "config.json").write_text(
        json.dumps(config)
    )


def test_runs_off_the_plans_protocol_are_refused(lc, tmp_path, capsys):
    root = tmp_path / "runs"
    for variant in (REF, GATED, BESIDE):
        _runs(root, variant, range(100, 105))
        for seed in range(5):
            _config(root, variant, seed)
    plan = lc.load_check_plan(PLAN, root)
    # The engines, snapshot cadences and policy frequencies differ as the plan says.
    assert lc.protocol_problems(plan) == []
    _config(root, GATED, 3, eval_episodes=5)
    _config(root, BESIDE, 0, sac={"batch_size": 256, "policy_frequency": 2})
    _config(root, REF, 1, sac={"batch_size": 512, "policy_frequency": 2})
    problems = lc.protocol_problems(plan)
    assert any(p.endswith("seed3: eval_episodes 5, 10 in the plan") for p in problems)
    assert any("sb3/Hopper-v5/full/seed1: policy_frequency 2, 1 in the plan's sb3" in p
               for p in problems)  # fmt: skip
    assert any(p.startswith("sac but policy_frequency differs between the runs: ")
               and '"batch_size": 256' in p for p in problems)  # fmt: skip
    assert lc.main(["--root", str(root), "--out", str(tmp_path / "x.md")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "do not follow one protocol" in err
