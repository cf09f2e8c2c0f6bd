"""benchmarks/copy_finished_logs.py: only finished runs, only the three small files."""

from __future__ import annotations

import importlib.util
from pathlib import Path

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
