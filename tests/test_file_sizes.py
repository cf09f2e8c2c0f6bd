"""The repository-size guard of .ci/run and pre-commit (scripts/check_file_sizes.py)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location(
    "check_file_sizes", Path(__file__).parents[1] / "scripts" / "check_file_sizes.py"
)
assert _spec and _spec.loader
sizes = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(sizes)


def test_large_files_are_refused_outside_pretrained(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "confounded_envs" / "pretrained").mkdir(parents=True)
    Path("big.npz").write_bytes(b"x" * 3000)
    Path("small.csv").write_bytes(b"x" * 100)
    Path("confounded_envs/pretrained/ok.safetensors").write_bytes(b"x" * 3000)
    files = ["big.npz", "small.csv", "confounded_envs/pretrained/ok.safetensors", "gone.txt"]
    assert sizes.too_large(files, 2000) == [("big.npz", 3000)]
    assert sizes.main(["--max-mb", str(2000 / 2**20), *files]) == 1
    assert "big.npz" in capsys.readouterr().err
    assert sizes.main(["small.csv"]) == 0
