"""potentials.collect to target returns: each level is the snapshot where the recent
mean training return first reaches its target; a raised cap resumes; buffers grow."""

from __future__ import annotations

import csv
import json

import minari
import numpy as np
import pytest

from confounded_envs.errors import UserError
from potentials import collect
from potentials.collect import collect_sac
from potentials.collect.train import TargetNotReached, grow_buffer

KW = dict(
    levels=("simple", "expert"),
    steps_per_level=100,
    checkpoint_every=100,
    learning_starts=50,
    ref_episodes=2,
    progress=False,
)


def _buffer(work):
    from stable_baselines3.common.save_util import load_from_pkl  # our own file

    return load_from_pkl(work / json.loads((work / "state.json").read_text())["latest"]["buffer"])


def _stored(buf) -> int:
    return buf.buffer_size if buf.full else buf.pos


def _log(work):
    with (work / "train_log.csv").open() as f:
        return [(int(r["timesteps"]), float(r["mean_recent_return"])) for r in csv.DictReader(f)]


def _first_judged(work, target):
    """The first episode end whose mean of the last 10 returns met ``target`` (none is
    judged before the 10th episode)."""
    return next(t for i, (t, m) in enumerate(_log(work)) if i >= 9 and m >= target)


def test_unreached_target_keeps_the_checkpoint_and_a_larger_cap_resumes(minari_tmp, tmp_path):
    kw = dict(KW, out_dir=tmp_path / "work", target_returns=(0.0, 1e9))
    work = tmp_path / "work" / "Hopper-v5"
    with pytest.raises(TargetNotReached, match=r"'expert' did not reach .* 1e\+09 in 250 steps"):
        collect_sac("Hopper-v5", steps=250, **kw)
    state = json.loads((work / "state.json").read_text())
    assert state["timesteps"] == 250 and set(state["reached"]) == {"simple"}
    # Reaching a level disturbed nothing: every step's transition is stored, and every
    # episode's end is in the buffer (a stopped learn() would have lost one of each).
    buf = _buffer(work)
    assert _stored(buf) == 250 == buf.buffer_size
    assert int(buf.dones[:250].sum()) == len(_log(work))
    # The snapshot is at the first episode end whose recent mean met the target.
    simple = state["reached"]["simple"]
    first = _first_judged(work, 0.0)
    assert first > _log(work)[0][0]  # not the first episode's end: its window was not full
    assert simple["timesteps"] == first and simple["target"] == 0.0
    assert state["snapshots"] == {str(first): f"snapshot_{first}.zip"}
    assert (work / f"snapshot_{first}.zip").is_file() and list(minari_tmp.iterdir()) == []

    # A kill after a level's snapshot but before the next checkpoint (forged here: simple
    # "reached" at 260, past the checkpoint at 250): the resumed run, reseeded at 250,
    # forgets it and reaches the level again on its own path.
    forged = json.loads(json.dumps(state))
    forged["reached"]["simple"]["timesteps"] = 260
    forged["snapshots"]["260"] = "snapshot_260.zip"
    (work / "snapshot_260.zip").write_bytes(b"x")  # the killed path's snapshot file
    (work / "state.json").write_text(json.dumps(forged))

    # A larger cap continues from the checkpoint (its buffer grown); other targets are refused.
    with pytest.raises(TargetNotReached, match="in 400 steps"):
        collect_sac("Hopper-v5", steps=400, **kw)
    again = json.loads((work / "state.json").read_text())
    assert again["timesteps"] == 400 and again["reached"]["simple"]["timesteps"] == 250
    assert "260" not in again["snapshots"] and "250" in again["snapshots"]
    assert not (work / "snapshot_260.zip").exists()  # forgotten with its level
    assert _stored(_buffer(work)) == 400 == _buffer(work).buffer_size
    ts = [t for t, _ in _log(work)]
    assert ts == sorted(ts) and ts[-1] > 250
    with pytest.raises(UserError, match="target_returns"):
        collect_sac("Hopper-v5", steps=400, **dict(kw, target_returns=(0.0, 5.0)))


def test_targets_met_at_once_share_a_snapshot_and_are_recorded(minari_tmp, tmp_path):
    # Hopper's healthy reward makes any episode's return > 1: both met at the 10th's end.
    kw = dict(KW, steps=400, target_returns=(0.0, 1.0), out_dir=tmp_path / "work")
    out = collect_sac("Hopper-v5", dataset_version=3, **kw)
    assert out["datasets"] == ["confounded/hopper/simple-v3", "confounded/hopper/expert-v3"]
    assert out["work_dir"] == tmp_path / "work" / "Hopper-v5-v3"  # a version's own work dir
    work = out["work_dir"]
    state = json.loads((work / "state.json").read_text())
    first = _first_judged(work, 1.0)
    # Training ends at the last level's episode end, that step's transition unstored.
    assert _stored(_buffer(work)) == first - 1
    assert {v["timesteps"] for v in state["reached"].values()} == {first}
    assert out["timesteps"] == first < 400  # training stops once every level is met
    assert [out["levels"][lv]["budget"] for lv in ("simple", "expert")] == [first, first]
    assert out["levels"]["expert"]["target_return"] == 1.0
    meta = minari.load_dataset("confounded/hopper/expert-v3").storage.metadata
    assert meta["budget"] == first and meta["target_return"] == 1.0
    assert meta["recent_mean_at_snapshot"] == pytest.approx(
        state["reached"]["expert"]["recent_mean"]
    )
    row = next(ln for ln in collect.report().splitlines() if "expert-v3" in ln)
    assert f"| expert | {first} | 1 |" in row  # the report's budget and target columns
    # Rerunning finds it done.
    assert collect_sac("Hopper-v5", dataset_version=3, **kw)["resumed_from"] == first


def test_a_budget_run_resumes_with_a_larger_last_budget(minari_tmp, tmp_path):
    # The buffer is capped at the largest budget; a raised one grows it on resume.
    kw = dict(KW, out_dir=tmp_path / "work", steps_per_level=50)
    collect_sac("Hopper-v5", budgets=(100, 200), **kw)
    work = tmp_path / "work" / "Hopper-v5"
    # A work dir written before target returns existed has no such key.
    state = json.loads((work / "state.json").read_text())
    del state["config"]["target_returns"], state["reached"]
    (work / "state.json").write_text(json.dumps(state))
    out = collect_sac("Hopper-v5", budgets=(100, 300), overwrite=True, **kw)
    assert out["resumed_from"] == 200 and out["timesteps"] == 300
    buf = _buffer(work)
    assert buf.buffer_size == 300 and buf.full and buf.pos == 0  # grown, not wrapped


def _sac(buffer_size: int, steps: int):
    import gymnasium as gym
    from stable_baselines3 import SAC

    model = SAC(
        "MlpPolicy",
        gym.make("Pendulum-v1"),
        buffer_size=buffer_size,
        seed=0,
        learning_starts=steps,
        device="cpu",
    )
    model.learn(steps)
    return model


def test_grow_buffer_keeps_the_samples_and_refuses_what_it_cannot_keep():
    model = _sac(buffer_size=100, steps=60)
    old = model.replay_buffer
    arrays = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
    kept = {a: getattr(old, a)[:60].copy() for a in arrays}
    np.random.seed(3)
    before = old.sample(8).observations.numpy()
    grow_buffer(model, 250)
    buf = model.replay_buffer
    assert buf.buffer_size == 250 == model.buffer_size and buf.pos == 60 and not buf.full
    for a in arrays:
        np.testing.assert_array_equal(getattr(buf, a)[:60], kept[a])
        assert getattr(buf, a).shape[0] == 250 and not getattr(buf, a)[60:].any()
    np.random.seed(3)
    np.testing.assert_array_equal(buf.sample(8).observations.numpy(), before)
    with pytest.raises(UserError, match="cannot resize"):
        grow_buffer(model, 50)  # fewer rows than stored
    wrapped = _sac(buffer_size=40, steps=60)
    with pytest.raises(UserError, match="cannot resize"):
        grow_buffer(wrapped, 100)  # the oldest rows are gone


@pytest.mark.parametrize(
    "args, message",
    [
        (["--target-returns", "5,1"], "increasing"),
        (["--target-returns", "5"], "2 levels"),
    ],
)
def test_bad_targets_are_one_error_line(args, message, minari_tmp, tmp_path, capsys):
    argv = ["--task", "Hopper-v5", "--levels", "a,b", "--out-dir", str(tmp_path / "w"), *args]
    assert collect.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and not (tmp_path / "w").exists()


@pytest.mark.parametrize("value", ["1,x", "nan", ","])
def test_unparsable_targets_are_usage_errors(value, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        collect.main(["--task", "Hopper-v5", "--target-returns", value])
    assert e.value.code == 2
    assert "argument --target-returns: must be" in capsys.readouterr().err


def test_budgets_and_targets_exclude_each_other(capsys):
    with pytest.raises(SystemExit):
        collect.main(["--task", "Hopper-v5", "--budgets", "1,2", "--target-returns", "1,2"])
    assert "not allowed with argument" in capsys.readouterr().err
    with pytest.raises(UserError, match="not both"):
        collect_sac("Hopper-v5", budgets=(1, 2), target_returns=(1.0, 2.0))


def test_each_level_is_logged_beside_its_target_with_a_note_when_far(capsys):
    from types import SimpleNamespace

    from potentials.collect.snapshots import _say_how_far_from_targets

    run = SimpleNamespace(base_id="X-v0", levels=["a", "b"], target_returns=[10.0, 100.0])
    ep = lambda r: {"rewards": np.full(4, r / 4)}  # noqa: E731
    # span 100 - 0: a is 5 off (fine), b is 30 off (more than a quarter of it)
    _say_how_far_from_targets(run, {"a": [ep(15.0)], "b": [ep(70.0)]}, ref_min=0.0)
    a, b = capsys.readouterr().out.splitlines()
    assert a.endswith("level a recorded mean return 15.0, target 10")
    assert b.endswith(
        "level b recorded mean return 70.0, target 100 (note: more than a "
        "quarter of the random-to-expert span away)"
    )
    _say_how_far_from_targets(SimpleNamespace(target_returns=None), {}, 0.0)  # fixed budgets
    assert capsys.readouterr().out == ""
