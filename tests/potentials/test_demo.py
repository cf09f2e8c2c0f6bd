"""``python -m potentials.demo``: the README's first command runs end to end, on one thread."""

from __future__ import annotations

import pytest
import torch

from potentials import demo


@pytest.mark.slow
def test_demo_runs_the_whole_path_on_one_thread(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "unused"))  # restored after
    torch.set_num_threads(2)  # the autouse fixture restores the count afterwards
    assert demo.main(["--out", str(tmp_path), "--sac-steps", "150"]) == 0
    out = capsys.readouterr().out
    assert "[3/3] SAC" in out and "eval episodes: true return" in out and "done in" in out
    assert (tmp_path / "checkpoints" / demo.ENV_ID / "causal.safetensors").is_file()
    assert torch.get_num_threads() == 1


def test_demo_bad_flag_is_a_usage_line(capsys):
    with pytest.raises(SystemExit) as e:
        demo.main(["--sac-steps", "0"])
    assert e.value.code == 2 and "argument --sac-steps: must be" in capsys.readouterr().err
