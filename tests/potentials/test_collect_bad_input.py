"""Bad input to ``python -m potentials.collect``, a full disk, and the help of both CLIs."""

from __future__ import annotations

import argparse
import errno
import io
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from confounded_envs.errors import UserError
from potentials import collect
from potentials.atomic import atomic_json
from potentials.collect.cache import load_episodes, save_episodes
from potentials.collect.cli import parser as collect_parser
from potentials.diskfull import DiskFullError, disk_full_is_user_error, is_disk_full
from potentials.fit import METHOD_SPECS, build_parser
from potentials.fit import parse_args as fit_parse_args

PROG = "python -m potentials.collect"


@pytest.mark.parametrize(
    "flag, value",
    [
        ("--steps", "0"),
        ("--budgets", "100,-5"),
        ("--budgets", "1e3"),
        ("--threads", "0"),
        ("--checkpoint-every", "0"),
        ("--steps-per-level", "-1"),
        ("--episodes-per-level", "0"),
        ("--seed", "-1"),
        ("--learning-starts", "-1"),
        ("--max-episode-steps", "0"),
        ("--ref-episodes", "x"),
    ],
)
def test_bad_flag_is_one_usage_line(flag, value, minari_tmp, tmp_path, capsys):
    args = ["--task", "Hopper-v5", "--out-dir", str(tmp_path / "work"), flag, value]
    with pytest.raises(SystemExit) as e:
        collect.main(args)
    assert e.value.code == 2
    assert f"error: argument {flag}: must be" in capsys.readouterr().err
    assert not (tmp_path / "work").exists() and list(minari_tmp.iterdir()) == []


@pytest.mark.parametrize(
    "args, message",
    [
        ([], "--task is required"),
        (["--task", "Hopper-v5", "--tiny", "--levels", "tiny-fast"], "unknown tiny levels"),
        (["--task", "Hopper-v5", "--budgets", "400,200", "--levels", "a,b"], "increasing"),
        (["--task", "Hopper-v5", "--budgets", "100", "--levels", "a,b"], "2 levels"),
        (["--task", "NoSuchTask-v0"], "cannot make task 'NoSuchTask-v0'"),
        (["--task", "NoSuchTask-v0", "--tiny"], "cannot make task 'NoSuchTask-v0'"),
        (["--task", "FrozenLake-v1", "--tiny"], "FrozenLake-v1 has observation space Discrete"),
        (["--task", "MountainCar-v0"], "MountainCar-v0 has action space Discrete(3)"),
    ],
)
def test_user_mistake_is_one_error_line(args, message, minari_tmp, tmp_path, capsys):
    assert collect.main([*args, "--out-dir", str(tmp_path / "work")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"{PROG}: error: ") and message in err[0]
    assert not (tmp_path / "work").exists()


@pytest.mark.parametrize(
    "kw", [{"threads": 0}, {"checkpoint_every": 0}, {"steps_per_level": -5}, {"steps": 0}]
)
def test_collect_sac_refuses_bad_settings_before_the_work_dir(kw, tmp_path):
    with pytest.raises(UserError, match="must be > 0"):
        collect.collect_sac("Hopper-v5", out_dir=tmp_path / "work", **kw)
    assert not (tmp_path / "work").exists()


def test_refusals_are_user_errors():
    assert issubclass(collect.CollectRefused, UserError)
    from potentials.minari_io import DatasetExistsError, DatasetNotFoundError

    assert issubclass(DatasetNotFoundError, UserError)
    assert issubclass(DatasetNotFoundError, FileNotFoundError)
    assert issubclass(DatasetExistsError, FileExistsError)
    from potentials.transitions import resolve_env

    with pytest.raises(UserError, match="unknown env ID"):
        resolve_env("ConfoundedNope-v0")


@pytest.mark.parametrize(
    "error",
    [
        RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 64 vs 0"),
        RuntimeError("PytorchStreamWriter failed writing file data/0: file write failed"),
        OSError(errno.ENOSPC, "No space left on device"),
        Exception("Error while serializing: IoError(Os { code: 28, kind: StorageFull, ...})"),
        # safetensors 0.8 on a full tmpfs (torch and numpy save_file alike)
        Exception("Error while serializing: I/O error: No space left on device (os error 28)"),
    ],
)
def test_disk_full_is_recognised(error, tmp_path):
    assert is_disk_full(error)
    tmp = tmp_path / "x.tmp"
    tmp.write_text("partial")
    with pytest.raises(DiskFullError, match="disk full: could not write .*x.json") as e:
        with disk_full_is_user_error(tmp_path / "x.json", cleanup=[tmp]):
            raise error
    assert not tmp.exists() and isinstance(e.value, UserError)


class _FullDisk(io.RawIOBase):
    """A file whose disk fills after ``capacity`` bytes, as a real full disk does."""

    def __init__(self, capacity: int):
        self.left = capacity

    def writable(self) -> bool:
        return True

    def write(self, b) -> int:
        if len(b) > self.left:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.left -= len(b)
        return len(b)


@pytest.mark.parametrize("capacity", [0, 100, 5000])
def test_torch_save_on_a_full_disk_is_recognised(capacity):
    # Whatever this torch version raises (OSError, "unexpected pos", "file write failed").
    with pytest.raises(Exception) as e:
        torch.save(torch.zeros(100_000), _FullDisk(capacity))
    assert is_disk_full(e.value), repr(e.value)


@pytest.mark.parametrize(
    "error",
    [
        OSError(errno.EACCES, "Permission denied"),
        # torch's zip writer failing for a reason other than a short write: a bug, not a
        # full disk, so it keeps its traceback
        RuntimeError("[enforce fail at inline_container.cc:603] . Writer is already finalized"),
        RuntimeError(
            "PytorchStreamReader failed reading zip archive: failed finding central directory"
        ),
        RuntimeError("false INTERNAL ASSERT FAILED at inline_container.cc:792, please report"),
    ],
)
def test_other_errors_are_not_disk_full(error):
    assert not is_disk_full(error)


def test_other_errors_pass_through(tmp_path):
    with pytest.raises(PermissionError):
        with disk_full_is_user_error(tmp_path / "x"):
            raise PermissionError(errno.EACCES, "Permission denied")


def _episode(T: int = 3) -> dict:
    return {
        "observations": np.arange((T + 1) * 2, dtype=np.float64).reshape(T + 1, 2),
        "actions": np.zeros((T, 1), np.float32),
        "rewards": np.ones(T),
        "terminations": np.zeros(T, bool),
        "truncations": np.eye(1, T, T - 1, dtype=bool)[0],
        "seed": 4,
    }


def test_episode_cache_round_trip_and_disk_full(tmp_path, monkeypatch):
    path, want = tmp_path / "episodes_a_10.npz", {"steps": 3}
    save_episodes(path, [_episode(), _episode(2)], want)
    eps = load_episodes(path, want)
    assert [len(e["rewards"]) for e in eps] == [3, 2] and eps[1]["seed"] == 4
    np.testing.assert_array_equal(eps[1]["observations"], _episode(2)["observations"])
    assert load_episodes(path, {"steps": 4}) is None  # other settings: not this cache

    def full(file, **arrays):
        with open(file, "wb") as f:
            f.write(b"partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez", full)
    with pytest.raises(DiskFullError, match="episodes_b_10.npz"):
        save_episodes(tmp_path / "episodes_b_10.npz", [_episode()], want)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episodes_a_10.npz"]


def test_atomic_json_disk_full_leaves_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "state.json"
    atomic_json(path, {"timesteps": 100})

    def full(self, *a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(type(path), "write_text", full)
    with pytest.raises(DiskFullError, match="state.json"):
        atomic_json(path, {"timesteps": 200})
    monkeypatch.undo()
    assert json.loads(path.read_text()) == {"timesteps": 100}
    assert not path.with_suffix(".tmp").exists()


def _parsers() -> list[argparse.ArgumentParser]:
    return [collect_parser(), *(build_parser(m) for m in METHOD_SPECS)]


def test_every_flag_has_help_and_clean_defaults():
    for p in _parsers():
        text = p.format_help()
        for action in p._actions:
            if action.help is not argparse.SUPPRESS:
                assert action.help, f"{p.prog}: {action.option_strings} has no help"
        assert "``" not in text and "(default: None)" not in text and "(default: False)" not in text
    fit_help = _parsers()[1].format_help()
    assert "(default: 1028)" in fit_help and "--threads" in fit_help


def test_fit_threads_default_is_one():
    args, _ = fit_parse_args(["--env", "E", "--dataset", "d"])
    assert args.threads == 1


def test_disk_full_while_writing_a_dataset_leaves_no_half_dataset(minari_tmp, monkeypatch):
    import minari
    from minari.storage.datasets_root_dir import get_dataset_path

    from potentials.minari_io import is_local, staging_root_of, write_dataset

    def full(dataset_id, **kw):  # half a dataset where Minari writes it, then the disk fills
        (get_dataset_path(dataset_id) / "data").mkdir(parents=True)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(minari, "create_dataset_from_buffers", full)
    ep = {**_episode(), "observations": np.zeros((4, 11)), "actions": np.zeros((3, 3))}
    with pytest.raises(DiskFullError, match="z-v0"):
        write_dataset(
            "confounded/hopper/z-v0", [ep], "Hopper-v5", algorithm_name="t", description="t"
        )
    assert not is_local("confounded/hopper/z-v0")
    assert not (minari_tmp / "confounded" / "hopper" / "z-v0").exists()
    assert not (staging_root_of(minari_tmp) / "confounded" / "hopper" / "z-v0").exists()


def test_a_write_killed_midway_leaves_no_dataset_and_an_overwrite_keeps_the_old(
    minari_tmp, monkeypatch
):
    import minari
    from minari.storage.datasets_root_dir import get_dataset_path

    from potentials.minari_io import is_local, write_dataset

    ds = "confounded/hopper/k-v0"
    ep = {**_episode(), "observations": np.zeros((4, 11)), "actions": np.zeros((3, 3))}
    real = minari.create_dataset_from_buffers

    def killed(dataset_id, **kw):  # Minari has made data/ and begun, then the kill
        (get_dataset_path(dataset_id) / "data").mkdir(parents=True)
        raise KeyboardInterrupt

    monkeypatch.setattr(minari, "create_dataset_from_buffers", killed)
    with pytest.raises(KeyboardInterrupt):
        write_dataset(ds, [ep], "Hopper-v5", algorithm_name="t", description="t")
    assert not is_local(ds)  # a rerun writes it, rather than keeping half of it
    monkeypatch.setattr(minari, "create_dataset_from_buffers", real)
    write_dataset(ds, [ep], "Hopper-v5", algorithm_name="t", description="first")
    assert is_local(ds) and minari.load_dataset(ds).total_steps == 3
    monkeypatch.setattr(minari, "create_dataset_from_buffers", killed)
    with pytest.raises(KeyboardInterrupt):
        write_dataset(ds, [ep], "Hopper-v5", algorithm_name="t", description="t", overwrite=True)
    assert minari.load_dataset(ds).storage.metadata["description"] == "first"  # still whole
    monkeypatch.setattr(minari, "create_dataset_from_buffers", real)
    two = {**ep, "rewards": np.ones(3)}
    write_dataset(ds, [ep, two], "Hopper-v5", algorithm_name="t", description="2", overwrite=True)
    assert minari.load_dataset(ds).total_episodes == 2
    staged = minari_tmp / ".staging"  # hidden: Minari's listing skips it
    assert minari.list_local_datasets().keys() == {ds} and not list(staged.rglob("data"))


def test_work_dir_defaults_to_the_user_cache(monkeypatch, tmp_path):
    """SAC state lives outside the checkout, so a fresh clone can still resume."""
    from potentials.collect.cli import parser
    from potentials.collect.workdir import default_out_dir

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert default_out_dir() == tmp_path / "confounded-envs" / "collect"
    assert parser().parse_args(["--task", "Hopper-v5"]).out_dir == default_out_dir()
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert default_out_dir() == Path.home() / ".cache" / "confounded-envs" / "collect"


def test_missing_dataset_is_one_line_with_the_collect_command(minari_tmp):
    from potentials.minari_io import DatasetNotFoundError, fetch_dataset

    with pytest.raises(DatasetNotFoundError) as e:
        fetch_dataset("confounded/hopper/expert-v0")
    msg = str(e.value)
    assert "\n" not in msg and str(minari_tmp) in msg
    assert "python -m potentials.collect --task Hopper-v5 --levels " in msg
    assert isinstance(e.value, UserError)


def test_refusals_with_a_command_in_them_are_still_one_line(minari_tmp, capsys):
    """The Adroit refusal and an unreachable remote name a command; it goes on the
    error line itself (a CLI error is one ``error:`` line)."""
    from potentials.minari_io import _unreachable

    assert collect.main(["--task", "AdroitHandDoor-v1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "python -m potentials.collect --download D4RL/door/" in err[0]
    for ds_id in ("mujoco/hopper/expert-v0", "D4RL/door/human-v2"):
        assert "\n" not in str(_unreachable(ds_id, "connection refused"))


@pytest.mark.parametrize("where", ["missing_folder", "folder"])
def test_report_doc_that_cannot_be_written_is_one_line(where, minari_tmp, tmp_path, capsys):
    doc = tmp_path / "nonexistent" / "x.md" if where == "missing_folder" else tmp_path
    assert collect.main(["--report", "--doc", str(doc)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"{PROG}: error: doc file {doc}"), err
    assert not doc.parent.exists() if where == "missing_folder" else doc.is_dir()


@pytest.mark.parametrize("outcome", ["returns", "raises"])
def test_collect_sac_restores_the_callers_thread_count(outcome, tmp_path, monkeypatch):
    from potentials.collect import behaviour_sac as sac

    seen = []

    def load_state(run):
        seen.append(torch.get_num_threads())
        if outcome == "raises":
            raise RuntimeError("boom")

    def stopped(*a, **k):  # as --stop-after-steps: no recording, no datasets
        return SimpleNamespace(stopped=True, resumed_from=None, timesteps=0)

    monkeypatch.setattr(sac, "load_state", load_state)
    monkeypatch.setattr(sac, "train_to_budgets", stopped)
    torch.set_num_threads(2)  # the autouse fixture restores the count afterwards
    kw = {"out_dir": tmp_path / "work", "threads": 1, "steps": 100, "steps_per_level": 10}
    if outcome == "raises":
        with pytest.raises(RuntimeError, match="boom"):
            collect.collect_sac("Hopper-v5", **kw)
    else:
        assert collect.collect_sac("Hopper-v5", **kw)["datasets"] == []
    assert seen == [1] and torch.get_num_threads() == 2


def test_torch_threads_restores_on_error():
    from potentials.training import torch_threads

    torch.set_num_threads(2)
    with pytest.raises(KeyError), torch_threads(1):
        assert torch.get_num_threads() == 1
        raise KeyError
    assert torch.get_num_threads() == 2


def test_train_log_resume_drops_a_torn_last_row_and_refuses_damage(tmp_path):
    from confounded_envs.errors import UserError
    from potentials.collect.progress import CsvLog

    path = tmp_path / "train_log.csv"
    log = CsvLog(path, resume_at=0)
    for t, ret in ((100, 5.0), (200, 7.0), (300, 9.0)):
        log.add(t, ret, 100)
    whole = path.read_text()
    path.write_text(whole + "40")  # a kill during the next row's append
    log = CsvLog(path, resume_at=300)
    assert list(log.recent) == [5.0, 7.0, 9.0] and path.read_text() == whole
    log = CsvLog(path, resume_at=200)  # rows past the checkpoint go
    assert list(log.recent) == [5.0, 7.0] and path.read_text().count("\n") == 3
    lines = whole.splitlines()
    path.write_text("\n".join([lines[0], "100,5.000,100", *lines[2:]]) + "\n")
    with pytest.raises(UserError, match=r"train_log.csv is damaged at data row 1; delete"):
        CsvLog(path, resume_at=300)


def test_a_second_collect_of_the_same_work_dir_is_refused(minari_tmp, tmp_path):
    import os

    from confounded_envs.errors import UserError
    from confounded_envs.resume import lock_work_dir
    from potentials.collect import collect_sac

    held = lock_work_dir(tmp_path / "work" / "Hopper-v5", "used")  # the first collect
    try:
        with pytest.raises(UserError, match=r"Hopper-v5 is being used by another process"):
            collect_sac("Hopper-v5", budgets=(100,), levels=("x",), out_dir=tmp_path / "work")
    finally:
        os.close(held)
    assert not any(minari_tmp.iterdir())  # refused before anything was written
