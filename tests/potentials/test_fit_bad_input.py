"""Bad input to ``python -m potentials.fit``: one ``error:`` line, exit 2, nothing written."""

from __future__ import annotations

import errno

import pytest
import torch

import potentials.causal
from potentials.causal import CausalConfig
from potentials.cql import CQLConfig
from potentials.fit import main, parse_args
from potentials.trex import TREXConfig

ID = "ConfoundedHopper-v5-mask2"
TINY = ["--model-epochs", "1", "--value-epochs", "1", "--batch-size", "128", "--hidden", "8"]


def _cmd(out, *extra, method="causal", datasets=("confounded/hopper/x-v0",)):
    ds = [a for d in datasets for a in ("--dataset", d)]
    return ["--env", ID, "--method", method, *ds, "--out", str(out), "--no-progress", *extra]


@pytest.mark.parametrize(
    "method, flag, value",
    [
        ("causal", "--model-epochs", "0"),
        ("causal", "--model-epochs", "-3"),
        ("causal", "--value-epochs", "0"),
        ("causal", "--batch-size", "0"),
        ("causal", "--threads", "0"),
        ("causal", "--gamma", "1.5"),
        ("causal", "--gamma", "1"),  # the value clip divides by 1 - gamma
        ("causal", "--policy-lr", "0"),
        ("causal", "--value-lr", "nan"),
        ("causal", "--tau", "0"),
        ("causal", "--val-fraction", "1"),
        ("cql", "--epochs", "0"),
        ("cql", "--gamma", "1"),  # no fixed point of the TD backup on truncated episodes
        ("cql", "--critic-lr", "-0.001"),
        ("cql", "--target-entropy", "inf"),
        ("trex", "--batch-pairs", "0"),
        ("trex", "--lr", "inf"),
    ],
)
def test_bad_flag_is_one_usage_line_and_no_folder(method, flag, value, tmp_path, capsys):
    out = tmp_path / "ckpt"
    with pytest.raises(SystemExit) as e:
        main(_cmd(out, flag, value, method=method))
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert f"error: argument {flag}: must be" in err[-1] and "Traceback" not in "".join(err)
    assert not out.exists()


@pytest.mark.parametrize(
    "make",
    [
        lambda: CausalConfig(model_epochs=0),
        lambda: CausalConfig(batch_size=-1),
        lambda: CausalConfig(gamma=float("nan")),
        lambda: CausalConfig(gamma=1.0),  # ZeroDivisionError after phase 1, before
        lambda: CausalConfig(log_density_min=0.0, log_density_max=-1.0),
        lambda: CQLConfig(epochs=2.5),
        lambda: CQLConfig(gamma=1.0),
        lambda: TREXConfig(n_pairs=0),
    ],
)
def test_bad_config_is_refused_when_made(make):
    with pytest.raises(ValueError, match="bad (Causal|CQL|TREX)Config") as e:
        make()
    assert type(e.value).__name__ == "UserError"


def test_config_error_names_every_bad_field():
    with pytest.raises(ValueError) as e:
        CausalConfig(model_epochs=-3, policy_lr=0.0)
    msg = str(e.value)
    assert "model_epochs must be an integer > 0, got -3" in msg
    assert "policy_lr must be a finite number > 0, got 0.0" in msg


def test_defaults_are_valid_and_threads_default_to_one():
    args, cfg = parse_args(["--env", ID, "--dataset", "x"])
    assert args.threads == 1 and cfg == CausalConfig()
    CQLConfig(), TREXConfig()  # no error


def test_fit_sets_one_thread_by_default(minari_tmp, tmp_path):
    torch.set_num_threads(2)  # the autouse fixture restores the count afterwards
    assert main(_cmd(tmp_path, *TINY)) == 2  # the dataset is missing: fails after setup
    assert torch.get_num_threads() == 1


def test_unknown_device_is_a_user_error(minari_tmp, tmp_path, capsys):
    assert main(_cmd(tmp_path, "--device", "tpu")) == 2
    err = capsys.readouterr().err
    assert err.startswith("python -m potentials.fit: error: unknown device 'tpu'")


def test_internal_bug_keeps_its_traceback(tiny_levels, tmp_path, monkeypatch):
    def broken(*a, **k):
        raise KeyError("a bug, not a user mistake")

    monkeypatch.setattr(potentials.causal, "fit_causal", broken)
    with pytest.raises(KeyError, match="a bug"):
        main(_cmd(tmp_path, *TINY, datasets=tiny_levels))


def _full_torch_save(real):
    def save(obj, path, *a, **k):
        real(obj, path, *a, **k)  # a partial file is left, as a real full disk does
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 64 vs 0")

    return save


def test_disk_full_in_snapshot_is_one_line_and_no_tmp(tiny_levels, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(torch, "save", _full_torch_save(torch.save))
    assert main(_cmd(tmp_path, *TINY, datasets=tiny_levels)) == 2
    err = capsys.readouterr().err
    run_dir = tmp_path / ID / "causal.run"
    assert "error: disk full: could not write" in err and str(run_dir / "phase1_models.pt") in err
    assert "df -h" in err and len(err.strip().splitlines()) == 1
    assert list(run_dir.glob("*.tmp")) == []


def test_disk_full_in_checkpoint_removes_the_partial_files(
    tiny_levels, tmp_path, monkeypatch, capsys
):
    import safetensors.numpy

    def full(arrays, path, *a, **k):
        with open(path, "wb") as f:
            f.write(b"partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(safetensors.numpy, "save_file", full)
    assert main(_cmd(tmp_path, *TINY, datasets=tiny_levels)) == 2
    err = capsys.readouterr().err
    weights = tmp_path / ID / "causal.safetensors"
    assert "disk full" in err and str(weights) in err
    assert not weights.exists() and not weights.with_suffix(".json").exists()


@pytest.mark.parametrize("argv", [["--method", "constant"], _cmd("out", method="constant")])
def test_constant_is_never_fitted(argv, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert "method 'constant' is never fitted: it is derived from the causal checkpoint" in err
    assert not list(tmp_path.iterdir())
