"""benchmarks/check_run_versions.py: the next seeds run under the experiment's versions."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from confounded_envs.benchmark.runner import versions

_spec = importlib.util.spec_from_file_location(
    "check_run_versions", Path(__file__).parents[1] / "benchmarks" / "check_run_versions.py"
)
assert _spec and _spec.loader
check = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(check)


def _run(root: Path, seed: int, got: dict[str, str]) -> None:
    run = root / "Hopper-v5" / "none" / f"seed{seed}"
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"versions": got}))


def test_matching_versions_pass_and_own_code_is_not_a_difference(tmp_path, capsys):
    _run(tmp_path, 0, {**versions(), "git": "a"})
    _run(tmp_path, 1, {**versions(), "git": "b"})
    assert check.main([str(tmp_path)]) == 0
    assert "match" in capsys.readouterr().out


def test_another_installed_mujoco_is_refused_with_the_pin(tmp_path, capsys):
    _run(tmp_path, 0, {**versions(), "mujoco": "0.0.1"})
    assert check.main([str(tmp_path)]) == 1
    assert "pip install mujoco==0.0.1" in capsys.readouterr().err


def test_runs_that_disagree_among_themselves_are_named(tmp_path, capsys):
    _run(tmp_path, 0, versions())
    _run(tmp_path, 1, {**versions(), "numpy": "0.1"})
    assert check.main([str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "seed0" in err and "seed1" in err and "numpy" in err


@pytest.mark.parametrize("argv", [[], ["a", "b"]])
def test_usage(argv, capsys):
    assert check.main(argv) == 2
    assert "check_run_versions.py" in capsys.readouterr().err


def test_no_runs_yet_is_nothing_to_match(tmp_path):
    assert check.main([str(tmp_path)]) == 0
