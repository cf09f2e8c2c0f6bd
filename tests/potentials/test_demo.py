"""``python -m potentials.demo``: the README's first command runs end to end, on one thread."""

from __future__ import annotations

import os
import tempfile

import pytest
import torch

from potentials import demo


@pytest.mark.slow
def test_demo_runs_the_whole_path_on_one_thread(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "unused"))  # restored after
    torch.set_num_threads(2)  # the autouse fixture restores the count afterwards
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    assert demo.main(["--out", str(tmp_path), "--sac-steps", "150"]) == 0
    assert list(tmp.glob("SB3-*")) == []  # SB3's default logger folder is in --out
    out = capsys.readouterr().out
    assert "[3/3] SAC" in out and "eval episodes: true return" in out and "done in" in out
    assert (tmp_path / "checkpoints" / demo.ENV_ID / "causal.safetensors").is_file()
    assert torch.get_num_threads() == 1


def test_demo_bad_flag_is_a_usage_line(capsys):
    with pytest.raises(SystemExit) as e:
        demo.main(["--sac-steps", "0"])
    assert e.value.code == 2 and "argument --sac-steps: must be" in capsys.readouterr().err


def _fake_steps(monkeypatch, fail: bool = False):
    """Stand-ins for the fit and SAC steps that leave files as the real ones do."""
    from confounded_envs.errors import UserError

    def fit(out):
        assert os.environ["MINARI_DATASETS_PATH"] == str(out / "minari")
        weights = out / "checkpoints" / demo.ENV_ID / "causal.safetensors"
        weights.parent.mkdir(parents=True)
        weights.write_bytes(b"x" * 1000)
        return weights

    def sac(weights, steps):
        if fail:
            raise UserError("SAC failed")

    monkeypatch.setattr(demo, "_fit", fit)
    monkeypatch.setattr(demo, "_sac", sac)


@pytest.mark.parametrize("fail", [False, True])
def test_demo_without_out_removes_its_temp_dir(fail, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "mine"))
    _fake_steps(monkeypatch, fail)
    assert demo.main([]) == (2 if fail else 0)
    assert list(tmp_path.glob("confounded-demo-*")) == []
    assert os.environ["MINARI_DATASETS_PATH"] == str(tmp_path / "mine")
    if not fail:
        last = capsys.readouterr().out.strip().splitlines()[-1]
        assert "temp files removed (pass --out DIR to keep them)" in last


def test_demo_with_out_keeps_its_files(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("MINARI_DATASETS_PATH", raising=False)
    _fake_steps(monkeypatch)
    assert demo.main(["--out", str(tmp_path / "keep")]) == 0
    assert (tmp_path / "keep" / "checkpoints" / demo.ENV_ID / "causal.safetensors").is_file()
    assert f"files in {tmp_path / 'keep'}" in capsys.readouterr().out
    assert "MINARI_DATASETS_PATH" not in os.environ


def test_demo_help_says_the_temp_dir_is_removed(capsys):
    with pytest.raises(SystemExit):
        demo.main(["--help"])
    assert "removed at the end" in capsys.readouterr().out
