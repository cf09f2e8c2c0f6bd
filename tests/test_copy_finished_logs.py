"""benchmarks/copy_finished_logs.py: only finished runs, only the three small files;
and back (``--restore``) for a machine that lost its cache."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

from confounded_envs.benchmark.results import read_done

_spec = importlib.util.spec_from_file_location(
    "copy_finished_logs", Path(__file__).parents[1] / "benchmarks" / "copy_finished_logs.py"
)
assert _spec and _spec.loader
logs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(logs)


def test_only_finished_runs_and_only_their_logs_are_copied(tmp_path):
    root, dest = tmp_path / "root", tmp_path / "dest"
    for seed, done in ((0, True), (1, False)):
        run = root / "Hopper-v5" / "full" / f"seed{seed}"
        (run / "snapshot").mkdir(parents=True)
        for name in ("eval.csv", "train.csv", "config.json", "snapshot/model.zip"):
            (run / name).write_text(name)
        if done:
            (run / "done.json").write_text('{"timesteps": 10}')
    copied, left = logs.copy_finished(root, dest)
    assert copied == [Path("Hopper-v5/full/seed0")] and left == [Path("Hopper-v5/full/seed1")]
    out = dest / "Hopper-v5" / "full" / "seed0"
    assert sorted(p.name for p in out.iterdir()) == ["config.json", "eval.csv", "train.csv"]
    assert not (dest / "Hopper-v5" / "full" / "seed1").exists()


def _committed(dest: Path, seed: int, last: int, total: int = 8) -> Path:
    run = dest / "Hopper-v5" / "none" / f"seed{seed}"
    run.mkdir(parents=True)
    rows = "".join(f"{t},1.0\n" for t in range(4, last + 1, 4))
    (run / "eval.csv").write_text("timesteps,mean\n" + rows)
    (run / "train.csv").write_text("timesteps,return\n")
    (run / "config.json").write_text(json.dumps({"total_steps": total, "seed": seed}))
    return run


def test_restore_puts_back_only_the_finished_runs_with_a_done_marker(tmp_path):
    dest, root = tmp_path / "docs_runs", tmp_path / "cache"
    _committed(dest, 0, last=8)  # finished
    _committed(dest, 1, last=4)  # half-way when committed: must be trained, not skipped
    _committed(dest, 2, last=8)
    mine = root / "Hopper-v5" / "none" / "seed2"
    mine.mkdir(parents=True)
    (mine / "eval.csv").write_text("this machine's own run")
    restored, skipped = logs.restore_finished(dest, root)
    assert restored == [Path("Hopper-v5/none/seed0")]
    assert skipped == [Path("Hopper-v5/none/seed1"), Path("Hopper-v5/none/seed2")]
    run = root / "Hopper-v5" / "none" / "seed0"
    assert read_done(run)["timesteps"] == 8  # what the runner reads to skip a finished run
    assert json.loads((run / "done.json").read_text())["restored_from"].endswith("seed0")
    for name in logs.FILES:  # byte for byte the committed logs
        assert (run / name).read_bytes() == (dest / "Hopper-v5/none/seed0" / name).read_bytes()
    assert (mine / "eval.csv").read_text() == "this machine's own run"
    assert not (root / "Hopper-v5" / "none" / "seed1").exists()
    # and back: copying the restored run into the repo gives the same files
    copied, _ = logs.copy_finished(root, tmp_path / "again")
    assert copied == [Path("Hopper-v5/none/seed0")]
