"""benchmarks/campaign_status.py reads a campaign's state from disk, as it is written."""

from __future__ import annotations

import importlib.util
import json
import os
from pathlib import Path

ROOT = Path(__file__).parents[2]
spec = importlib.util.spec_from_file_location("status", ROOT / "benchmarks" / "campaign_status.py")
status = importlib.util.module_from_spec(spec)
spec.loader.exec_module(status)


def _run(root: Path, env: str, arm: str, seed: int, step: int, done: bool = False, **kw) -> None:
    run = root / env / arm / f"seed{seed}"
    snap = kw.get("snapshot", "snapshot")
    (run / snap).mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"total_steps": kw.get("budget", 300)}))
    (run / snap / "state.json").write_text(json.dumps({"timesteps": step}))
    if done:
        (run / "done.json").write_text(json.dumps({"timesteps": 300}))


def test_runs_and_plan_stages_are_counted_from_the_files(tmp_path):
    env = "ConfoundedHopper-v5-mask2"
    _run(tmp_path, env, "none", 0, 300, done=True)
    _run(tmp_path, env, "none", 1, 100)
    _run(tmp_path, "Hopper-v5", "full", 0, 200)  # full runs live under the base task
    # A run of its own budget (the recurrent arm's 80 here), caught mid-swap.
    _run(tmp_path, env, "recurrent", 0, 50, budget=80, snapshot="snapshot.old")
    plan = tmp_path / "plan.yaml"
    plan.write_text(
        f"env: {env}\nbudget_steps: 300\n"
        "design:\n  stages:\n    - {none: 2, full: 1}\n    - {none: 3}\n"
    )
    # 2026-12-18 17:05 UTC, and the full run's an hour later.
    for run, t in ((tmp_path / env / "none" / "seed1", 1797613500),
                   (tmp_path / "Hopper-v5" / "full" / "seed0", 1797617100)):  # fmt: skip
        os.utime(run / "snapshot" / "state.json", (t, t))
    lines = status.tree_lines(tmp_path, 300, every=True)
    assert (
        f"  {env} none: 1/2 finished, the others at 100-100 (newest snapshot 12-18 17:05 UTC)"
        in lines
    )
    assert (
        "  Hopper-v5 full: 0/1 finished, the others at 200-200 (newest snapshot 12-18 18:05 UTC)"
        in lines
    )
    assert any(
        line.startswith(f"  {env} recurrent: 0/1 finished, the others at 50-50 (newest")
        for line in lines
    )
    assert "  seed-steps left in the runs started: 330" in lines  # 200 + 100 + 30
    stage1, stage2 = status.plan_lines(tmp_path, plan)
    assert "1/3 runs finished, 300 seed-steps left" in stage1
    assert "1/3 runs finished, 500 seed-steps left" in stage2  # seed 2 not started: 300


def test_collect_levels_reached_are_listed(tmp_path):
    work = tmp_path / "Hopper-v5-v1"
    work.mkdir()
    state = {"timesteps": 5000, "reached": {"simple": {"timesteps": 1200}}}
    (work / "state.json").write_text(json.dumps(state))
    assert (
        status.collect_lines(tmp_path)[1] == "  Hopper-v5-v1: 5,000 steps; reached simple at 1,200"
    )


def test_the_drivers_last_lines_say_what_failed(tmp_path):
    log = tmp_path / "campaign.log"
    log.write_text(
        "[campaign] refits: start x\nsome fit output\n[campaign] refits: FAILED y\n"
        "[campaign] ended z with failures (above): fix them and start it again\n"
    )
    lines = status.log_lines(log, last=2)
    assert lines == [
        f"{log}, last lines:",
        "  [campaign] refits: FAILED y",
        "  [campaign] ended z with failures (above): fix them and start it again",
    ]
    assert status.log_lines(tmp_path / "missing.log") == []
