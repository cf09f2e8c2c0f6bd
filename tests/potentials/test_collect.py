"""potentials.collect and potentials.minari_io: making, fetching and reporting datasets."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from importlib.metadata import version
from pathlib import Path

import gymnasium as gym
import minari
import numpy as np
import pytest

from potentials import collect
from potentials.collect import CollectRefused, check_collectable, collect_sac, main
from potentials.minari_io import (
    DatasetNotFoundError,
    DatasetUnreachableError,
    dataset_id,
    fetch_dataset,
    write_dataset,
)
from potentials.transitions import load_transitions

REPO = Path(__file__).resolve().parents[2]


def test_tiny_dataset_metadata(tiny_dataset):
    assert tiny_dataset == "confounded/hopper/tiny-v0" == dataset_id("Hopper-v5", "tiny")
    ds = minari.load_dataset(tiny_dataset)
    meta = ds.storage.metadata
    assert ds.total_steps >= 600 and ds.total_episodes == len(list(ds.iterate_episodes()))
    assert ds.env_spec.id == "Hopper-v5" and ds.env_spec.max_episode_steps == 50
    assert json.loads(meta["eval_env_spec"])["id"] == "Hopper-v5"
    assert ds.observation_space.shape == (11,)  # full observation stored
    assert "random" in meta["algorithm_name"] and meta["author"] and meta["description"]
    assert meta["budget"] == 0 and meta["seed"] == 0 and "record_seed" in meta
    assert meta["ref_min_score"] < meta["ref_max_score"]
    # Provenance: pinned requirements, the code that made it, no placeholder fields.
    assert f"mujoco=={version('mujoco')}" in meta["requirements"]
    assert f"gymnasium=={version('gymnasium')}" in meta["requirements"]
    assert meta["code_permalink"].startswith("confounded-envs ")
    assert "n/a" not in {str(meta.get("author_email")), str(meta.get("author"))}
    rets = np.array([ep.rewards.sum() for ep in ds.iterate_episodes()])
    assert meta["mean_return"] == pytest.approx(rets.mean())
    score = minari.get_normalized_score(ds, rets)
    assert np.all(np.isfinite(score))


def test_cli_tiny_and_existing_dataset_is_kept(minari_tmp, capsys):
    assert main(["--task", "Hopper-v5", "--tiny", "--steps-per-level", "300"]) == 0
    assert "confounded/hopper/tiny-v0" in capsys.readouterr().out
    steps = minari.load_dataset("confounded/hopper/tiny-v0").total_steps
    assert main(["--task", "Hopper-v5", "--tiny", "--steps-per-level", "900"]) == 0
    assert "already exists and was made the same way" in capsys.readouterr().out
    assert minari.load_dataset("confounded/hopper/tiny-v0").total_steps == steps
    # Made another way (another seed): refused, not silently kept.
    assert main(["--task", "Hopper-v5", "--tiny", "--steps-per-level", "300", "--seed", "1"]) == 2
    err = capsys.readouterr().err
    assert "made another way (seed 0 there, 1 here" in err and "--overwrite" in err
    assert minari.load_dataset("confounded/hopper/tiny-v0").total_steps == steps
    assert main(["--task", "Hopper-v5", "--tiny", "--steps-per-level", "900", "--overwrite"]) == 0
    assert minari.load_dataset("confounded/hopper/tiny-v0").total_steps >= 900


def test_sac_levels_stop_and_resume(minari_tmp, tmp_path):
    kw = dict(
        levels=("simple", "expert"),
        budgets=(200, 400),
        steps_per_level=150,
        out_dir=tmp_path / "work",
        checkpoint_every=100,
        learning_starts=50,
        ref_episodes=3,
        progress=False,
    )
    first = collect_sac("Hopper-v5", stop_after_steps=200, **kw)
    work = tmp_path / "work" / "Hopper-v5"
    state = json.loads((work / "state.json").read_text())
    assert first["timesteps"] == 200 and first["datasets"] == []
    assert state["timesteps"] == 200 and set(state["snapshots"]) == {"200"}
    assert (work / "snapshot_200.zip").is_file() and (work / "replay_buffer_200.pkl").is_file()
    assert not (work / "latest_100.zip").exists()  # older checkpoints are cleaned up
    for orphan in ("latest_150.zip", "replay_buffer_150.pkl"):  # a kill left them
        (work / orphan).write_bytes(b"x")

    second = collect_sac("Hopper-v5", **kw)
    assert not (work / "latest_150.zip").exists() and not (work / "replay_buffer_150.pkl").exists()
    assert second["resumed_from"] == 200 and second["timesteps"] == 400
    assert second["datasets"] == ["confounded/hopper/simple-v0", "confounded/hopper/expert-v0"]
    for ds_id, budget in zip(second["datasets"], (200, 400), strict=True):
        ds = minari.load_dataset(ds_id)
        meta = ds.storage.metadata
        assert meta["budget"] == budget and meta["level"] in ds_id
        assert meta["resumed_at"] == ("none" if budget == 200 else "200")  # before its snapshot
        assert "SAC" in meta["algorithm_name"] and "stochastic" in meta["actions"]
        assert ds.total_steps >= 150 and ds.env_spec.id == "Hopper-v5"
        assert meta["ref_max_score"] == pytest.approx(
            max(v["mean_return"] for v in second["levels"].values())
        )
    with (work / "train_log.csv").open() as f:
        rows = list(csv.DictReader(f))
    ts = [int(r["timesteps"]) for r in rows]
    assert ts == sorted(ts) and 0 < ts[-1] <= 400 and any(t > 200 for t in ts)
    # Stochastic recording: the same state does not always give the same action.
    tr = load_transitions(["confounded/hopper/expert-v0"], "ConfoundedHopper-v5-mask2")
    assert tr.actions.std(axis=0).min() > 1e-3
    # A rerun finds everything done; other settings in the same work dir are refused.
    assert collect_sac("Hopper-v5", **kw)["resumed_from"] == 400
    with pytest.raises(ValueError, match="other settings"):
        collect_sac("Hopper-v5", seed=1, **kw)


def test_killed_run_resumes_from_checkpoint(minari_tmp, tmp_path):
    cmd = [
        sys.executable,
        "-m",
        "potentials.collect",
        "--task",
        "Hopper-v5",
        "--levels",
        "simple,expert",
        "--budgets",
        "200,500",
        "--learning-starts",
        "50",
        "--checkpoint-every",
        "100",
        "--steps-per-level",
        "100",
        "--ref-episodes",
        "2",
        "--out-dir",
        str(tmp_path / "work"),
        "--no-progress",
    ]
    env = {**os.environ, "MINARI_DATASETS_PATH": str(minari_tmp)}
    state = tmp_path / "work" / "Hopper-v5" / "state.json"
    proc = subprocess.Popen(
        cmd,
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    deadline = time.time() + 60
    while time.time() < deadline and not (
        state.is_file() and json.loads(state.read_text())["timesteps"] >= 100
    ):
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    killed_at = json.loads(state.read_text())["timesteps"]
    assert 100 <= killed_at < 500, "the run should have been killed mid-training"
    # The timeout only catches a hang: on a loaded 2-core machine the resume took > 120 s.
    out = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert f"resuming Hopper-v5 from {killed_at} steps" in out.stdout
    assert json.loads(state.read_text())["timesteps"] == 500
    assert minari.load_dataset("confounded/hopper/expert-v0").storage.metadata["budget"] == 500


def test_adroit_is_refused_with_d4rl_pointer(minari_tmp, capsys):
    with pytest.raises(CollectRefused, match="D4RL/door/human-v2"):
        check_collectable("AdroitHandDoor-v1")
    assert main(["--task", "AdroitHandRelocate-v1"]) == 2
    err = capsys.readouterr().err
    assert "SAC" in err and "D4RL/relocate/human-v2" in err and "--download" in err
    assert list(minari_tmp.iterdir()) == []


@pytest.mark.parametrize("endpoint", ["https://127.0.0.1:9", "https://192.0.2.1:443"])
def test_download_offline_fails_fast_with_local_command(minari_tmp, monkeypatch, endpoint):
    monkeypatch.setenv("HF_ENDPOINT", endpoint)  # refused / unroutable
    monkeypatch.delenv("HTTPS_PROXY", raising=False)
    monkeypatch.delenv("https_proxy", raising=False)
    t0 = time.time()
    with pytest.raises(DatasetUnreachableError) as e:
        fetch_dataset("mujoco/hopper/expert-v0", download=True, timeout=1.0)
    assert time.time() - t0 < 5
    msg = str(e.value)
    assert "not reachable" in msg and "mujoco/hopper/expert-v0" in msg
    assert "python -m potentials.collect --task Hopper-v5" in msg
    assert isinstance(e.value, FileNotFoundError)
    # Without --download nothing is tried: a plain not-found error.
    with pytest.raises(DatasetNotFoundError, match="--download"):
        fetch_dataset("mujoco/hopper/expert-v0")


def test_download_cli_reports_unreachable(minari_tmp, monkeypatch, capsys):
    monkeypatch.setenv("HF_ENDPOINT", "https://127.0.0.1:9")
    monkeypatch.delenv("HTTPS_PROXY", raising=False)
    monkeypatch.delenv("https_proxy", raising=False)
    assert main(["--download", "D4RL/door/human-v2"]) == 2
    err = capsys.readouterr().err
    assert "not reachable" in err and "cannot be made locally" in err


def test_report_and_doc(tiny_levels, tmp_path):
    table = collect.report()
    for ds_id in tiny_levels:
        assert f"`{ds_id}`" in table
    lines = [ln for ln in table.splitlines() if "tiny-random" in ln]
    n_eps = minari.load_dataset("confounded/hopper/tiny-random-v0").total_episodes
    assert f"| {n_eps} |" in lines[0]
    doc = tmp_path / "datasets.md"
    doc.write_text(f"# Datasets\n\nprose\n\n{collect.DOC_BEGIN}\nold\n{collect.DOC_END}\ntail\n")
    collect.update_doc(doc)
    text = doc.read_text()
    assert "prose" in text and "tail" in text and "old" not in text
    assert "confounded/hopper/tiny-still-v0" in text and text.count(collect.DOC_BEGIN) == 1


def test_record_episodes_is_seeded_and_complete():
    env = gym.make("Hopper-v5", max_episode_steps=30)
    zero = lambda obs: np.zeros(3, np.float32)  # noqa: E731
    a = collect.record_episodes(env, zero, n_episodes=2, seed=7)
    b = collect.record_episodes(env, zero, n_episodes=2, seed=7)
    np.testing.assert_array_equal(a[1]["observations"], b[1]["observations"])
    assert [e["seed"] for e in a] == [7, 8]
    for e in a:
        T = len(e["rewards"])
        assert e["observations"].shape == (T + 1, 11) and e["actions"].shape == (T, 3)
        assert e["truncations"][-1] and T == 30  # standing still reaches the time limit
    many = collect.record_episodes(env, zero, n_steps=70, seed=0)
    assert sum(len(e["rewards"]) for e in many) >= 70 and len(many) == 3


def test_default_budgets_and_validation():
    assert collect.default_budgets(["simple", "medium", "expert"], 120_000) == [
        10_000,
        40_000,
        120_000,
    ]
    assert collect.default_budgets(["a", "b"], 1000) == [500, 1000]
    with pytest.raises(ValueError, match="increasing"):
        collect_sac("Hopper-v5", levels=("simple", "expert"), budgets=(400, 200))


def test_write_dataset_refuses_to_overwrite(minari_tmp):
    ep = {
        "observations": np.zeros((3, 11)),
        "actions": np.zeros((2, 3)),
        "rewards": np.ones(2),
        "terminations": [False, True],
        "truncations": [False, False],
    }
    write_dataset("confounded/hopper/x-v0", [ep], "Hopper-v5", algorithm_name="t", description="t")
    with pytest.raises(FileExistsError, match="overwrite"):
        write_dataset(
            "confounded/hopper/x-v0", [ep], "Hopper-v5", algorithm_name="t", description="t"
        )
    bad = {**ep, "observations": np.zeros((2, 11))}
    with pytest.raises(ValueError, match="T\\+1"):
        write_dataset(
            "confounded/hopper/y-v0", [bad], "Hopper-v5", algorithm_name="t", description="t"
        )
