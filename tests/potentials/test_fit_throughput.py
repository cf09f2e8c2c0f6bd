"""``benchmarks/fit_throughput.py --authors PATH``: bad input is one line naming what is
missing; the f-string fix for the authors' code on Python 3.11 (tested on our own lines)."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

from confounded_envs.errors import UserError

REPO = Path(__file__).parents[2]
SCRIPT = REPO / "benchmarks" / "fit_throughput.py"
_spec = importlib.util.spec_from_file_location("fit_throughput", SCRIPT)
assert _spec and _spec.loader
ft = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ft)


def test_a_folder_without_the_authors_code_names_the_missing_files(tmp_path):
    (tmp_path / "fin_preprocess_offline_data.py").write_text("")
    with pytest.raises(UserError, match="no fin_train_value_state_new_continuous.py there"):
        ft.load_authors(tmp_path)
    with pytest.raises(UserError, match="no such folder"):
        ft.load_authors(tmp_path / "absent")


def test_the_cli_fails_in_one_line_before_any_timing(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = subprocess.run(
        [sys.executable, str(SCRIPT), "--authors", str(tmp_path), "--steps", "2"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "error: --authors" in lines[0]
    assert "fin_train_value_state_new_continuous.py" in lines[0] and not out.stdout


def test_nested_double_quotes_in_an_f_string_become_single():
    line = 'print(f"a {x:.1f} t: {now().strftime("%H:%M")} ok", "b")\n'
    assert ft._requote(line) == 'print(f"a {x:.1f} t: {now().strftime(\'%H:%M\')} ok", "b")\n'
    assert ft._requote('x = "plain {}"\n') == 'x = "plain {}"\n'
    src = f"x = 1\n{line}"
    fixed, lines = ft._fix_fstrings(src, "m.py")
    compile(fixed, "m.py", "exec")
    assert lines == ([2] if sys.version_info < (3, 12) else [])


def test_another_syntax_error_is_one_line_not_a_silent_rewrite():
    with pytest.raises(UserError, match=r"m.py line 2 does not compile"):
        ft._fix_fstrings("x = 1\ndef (:\n", "m.py")
