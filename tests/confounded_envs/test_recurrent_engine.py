"""The recurrent engine end to end on tiny budgets: run folders, memory resets, resume,
independence of seeds, and the method's bad input."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
from safetensors.torch import load_file

import confounded_envs  # noqa: F401
from confounded_envs.benchmark.cli import engines_for, main
from confounded_envs.benchmark.config import RunConfig, SACConfig
from confounded_envs.benchmark.engines import make_units, run_job, run_unit
from confounded_envs.benchmark.engines.recurrent.sac import RecurrentSAC
from confounded_envs.benchmark.plan import plan_jobs
from confounded_envs.errors import UserError
from confounded_envs.testing import assert_same_run, run_record

ENV = "ConfoundedHopper-v5-mask2"
TINY_SAC = SACConfig(net_arch=[16, 16], buffer_size=2_000, learning_starts=40, seq_len=6,
                     seq_batch=4)  # fmt: skip
TINY = dict(total_steps=120, eval_every=40, eval_episodes=2, snapshot_every=40,
            max_episode_steps=10, engine="recurrent")  # fmt: skip


def _cfg(tmp_path: Path, seed: int = 0, name: str = "runs", **kw) -> RunConfig:
    settings = {**TINY, "sac": replace(TINY_SAC), **kw}
    return RunConfig(ENV, "recurrent", seed, out=str(tmp_path / name), **settings)


def _run_dir(cfg: RunConfig) -> Path:
    return Path(cfg.out) / ENV / "recurrent" / f"seed{cfg.seed}"


def _files(cfg: RunConfig) -> dict[str, object]:
    return run_record(_run_dir(cfg))


def test_recurrent_run_writes_the_protocols_run_folder(tmp_path):
    cfg = _cfg(tmp_path)
    res = run_job(cfg)
    assert res.status == "finished" and res.timesteps == 120
    d = _run_dir(cfg)
    evals = (d / "eval.csv").read_text().splitlines()
    assert [line.split(",")[0] for line in evals[1:]] == ["40", "80", "120"]
    config = json.loads((d / "config.json").read_text())
    assert config["engine"] == "recurrent" and config["sac"]["seq_len"] == 6
    assert config["applied"] == {"shaped": False}
    assert "recurrent_design" in config["deviations"]
    tensors = load_file(str(d / "snapshot" / "learner.safetensors"))
    assert "actor.encoder.w_hh" in tensors and "critic.heads.net.output.weight" in tensors
    assert run_job(cfg).status == "skipped"


def test_memory_starts_fresh_at_every_episode_start_in_training_and_evaluation(
    tmp_path, monkeypatch
):
    """The actor's first step after every env reset (training, evaluation) starts from a
    zero state and zero previous action and reward; every later step does not."""
    import gymnasium as gym

    seen: list[object] = []
    observe, reset = RecurrentSAC.observe, gym.wrappers.TimeLimit.reset

    def record(self, x, h):
        seen.append((x.clone(), h.clone()))
        return observe(self, x, h)

    def mark(self, **kw):
        seen.append("reset")
        return reset(self, **kw)

    monkeypatch.setattr(RecurrentSAC, "observe", record)
    monkeypatch.setattr(gym.wrappers.TimeLimit, "reset", mark)
    run_job(_cfg(tmp_path, total_steps=40, eval_every=40, snapshot_every=40))
    steps = [i for i, s in enumerate(seen) if s != "reset"]
    assert len(steps) >= 40 + 2  # 40 training steps, then two eval episodes
    starts = 0
    for i in steps:
        x, h = seen[i]  # type: ignore[misc]
        fresh = seen[i - 1] == "reset"
        starts += fresh
        assert bool((h == 0).all()) == fresh, i
        history = x[..., 10:]  # previous action and reward (Hopper-mask2: 10 obs dims)
        if fresh:
            assert not history.any(), i
        elif seen[i - 2] != "reset":  # the step after a reset holds its first action
            assert history.any(), i
    assert starts >= 1 + 2 + 3  # the run's start, the eval episodes, the time limits


def test_seed_alone_and_among_others_give_identical_runs(tmp_path):
    alone = _cfg(tmp_path, seed=3, name="alone")
    run_unit([alone])
    among = [_cfg(tmp_path, seed=s, name="among") for s in (0, 3)]
    assert [r.status for r in run_unit(among)] == ["finished"] * 2
    assert_same_run(_files(alone), _files(among[1]))


def test_killed_run_resumes_bit_identically(tmp_path, monkeypatch):
    straight = _cfg(tmp_path, name="straight", keep_buffers=True)
    run_job(straight)
    killed = _cfg(tmp_path, name="killed", keep_buffers=True)
    real = RecurrentSAC.update
    calls = {"n": 0}

    def die_mid_way(self, batch, mask):
        calls["n"] += 1
        if calls["n"] == 60:  # step 100: after the snapshot at 80
            raise KeyboardInterrupt
        return real(self, batch, mask)

    monkeypatch.setattr(RecurrentSAC, "update", die_mid_way)
    with pytest.raises(KeyboardInterrupt):
        run_job(killed)
    monkeypatch.setattr(RecurrentSAC, "update", real)
    res = run_job(killed)
    assert res.resumed_from == 80
    assert_same_run(_files(straight), _files(killed))


def test_the_method_chooses_its_engine_and_units_keep_engines_apart(tmp_path, monkeypatch):
    # the default is "auto" (since the learning check passed): every arm finds its engine
    assert engines_for(None, ["none", "framestack", "recurrent"]) == {
        "batched": ["none"], "sb3": ["framestack"], "recurrent": ["recurrent"]
    }  # fmt: skip
    assert engines_for("auto", ["causal", "recurrent"]) == {
        "batched": ["causal"], "recurrent": ["recurrent"]
    }  # fmt: skip
    # with sb3 as the default (a caller's choice), recurrent still runs on its own engine
    import confounded_envs.benchmark.cli as cli

    monkeypatch.setattr(cli, "DEFAULT_ENGINE", "sb3")
    assert engines_for(None, ["none", "recurrent"]) == {"sb3": ["none"], "recurrent": ["recurrent"]}
    assert engines_for("batched", ["recurrent"]) == {"batched": ["recurrent"]}  # refused later
    recurrent = [_cfg(tmp_path, seed=s) for s in range(2)]
    batched = [replace(c, method="none", engine="batched") for c in recurrent]
    units = make_units(recurrent + batched, workers=1)
    assert sorted([(c.engine, c.seed) for c in u] for u in units) == [
        [("batched", 0), ("batched", 1)], [("recurrent", 0), ("recurrent", 1)]
    ]  # fmt: skip


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--methods", "recurrent", "--engine", "batched"], "runs on its own engine"),
        (["--methods", "none", "--engine", "recurrent"], "trains only method 'recurrent'"),
        (["--methods", "recurrent", "--seq-len", "0"], "--seq-len: must be an integer > 0"),
        (["--methods", "recurrent", "--seq-len", "1001"], "give 1 to 1000"),
        (["--methods", "recurrent", "--seq-batch", "0"], "--seq-batch: must be an integer > 0"),
        (["--methods", "recurrent-causal"], "recurrent SAC with a shaping is out of scope"),
    ],
)
def test_bad_recurrent_settings_fail_in_one_line_before_training(tmp_path, capsys, argv, message):
    try:
        code = main(["run", "--env", ENV, "--steps", "100", "--out", str(tmp_path), *argv])
    except SystemExit as e:  # argparse's usage error: a flag's own type refused it
        code = e.code
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_seq_len_is_checked_against_the_episode_limit_given(tmp_path):
    too_long = _cfg(tmp_path, sac=replace(TINY_SAC, seq_len=11))
    with pytest.raises(UserError, match="longer than an episode.*give 1 to 10"):
        plan_jobs([ENV], ["recurrent"], [0], too_long)
    with pytest.raises(UserError, match="longer than an episode.*give 1 to 10"):
        run_job(too_long)  # a job made without plan_jobs is refused too


def test_the_loaded_policy_replays_the_logged_evaluation(tmp_path):
    """load_recurrent_policy, reset and told each reward, earns what the run logged."""
    from confounded_envs.benchmark.engines.recurrent.policy import load_recurrent_policy
    from confounded_envs.benchmark.envs import make_eval_env
    from confounded_envs.benchmark.evaluation import eval_index_of, eval_seeds
    from confounded_envs.benchmark.policies import load_policy

    cfg = _cfg(tmp_path)
    run_job(cfg)
    policy = load_recurrent_policy(_run_dir(cfg))
    env = make_eval_env(ENV, "recurrent", max_episode_steps=cfg.max_episode_steps)
    returns = []
    for seed in eval_seeds(cfg.seed, eval_index_of(120, cfg.eval_every), cfg.eval_episodes):
        obs, _ = env.reset(seed=seed)
        policy.reset()
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(policy(obs))
            policy.reward(float(r))
            total, done = total + float(r), term or trunc
        returns.append(total)
    last = (_run_dir(cfg) / "eval.csv").read_text().splitlines()[-1].split(",")
    assert [float(v) for v in last[3:]] == pytest.approx(returns, rel=1e-6)
    with pytest.raises(UserError, match="load_recurrent_policy"):
        load_policy(_run_dir(cfg))


def test_what_the_runner_stores_is_each_episodes_history_and_its_true_ends(tmp_path, monkeypatch):
    """The stored transitions, as the runner hands them to the buffer: within an episode
    each previous action and reward is the one before (zeros at its start) and the
    episode number stays; it grows by one at each reset; only a fall is stored as a
    termination, never a time-limit end (10 steps here), which bootstraps. (A fall is
    Hopper-v5's unhealthy state: height <= 0.7 or |angle| >= 0.2, the masked
    observation's first two dims; mask2 hides the thigh joint angle.)"""
    import numpy as np

    from confounded_envs.benchmark.engines.recurrent.buffer import SequenceBuffer

    stored: list[tuple] = []
    real = SequenceBuffer.add_step

    def record(self, *args):
        stored.append(tuple(np.array(a, copy=True) for a in args))
        return real(self, *args)

    monkeypatch.setattr(SequenceBuffer, "add_step", record)
    run_job(_cfg(tmp_path))
    fields = map(np.array, zip(*stored, strict=True))
    obs, action, reward, next_obs, terminated, prev_a, prev_r, episode = fields
    assert len(stored) == 120
    starts = np.r_[0, np.flatnonzero(np.diff(episode)) + 1]
    assert set(np.diff(episode)) <= {0, 1} and episode[0] >= 0
    ends = np.r_[starts[1:] - 1, len(stored) - 1]
    lengths = ends - starts + 1
    fell = (next_obs[:, 0] <= 0.7) | (np.abs(next_obs[:, 1]) >= 0.2)
    np.testing.assert_array_equal(terminated, fell)
    assert set(np.flatnonzero(terminated)) <= set(ends)  # only at an episode's last step
    timed_out = ends[(lengths == 10) & ~fell[ends]]
    assert len(timed_out) >= 5  # ends that are truncations, stored as not terminated
    for i in range(1, len(stored)):
        if i in starts:  # a reset: memory starts again
            assert not prev_a[i].any() and prev_r[i] == 0
        else:  # the same episode goes on
            np.testing.assert_array_equal(obs[i], next_obs[i - 1])
            np.testing.assert_array_equal(prev_a[i], action[i - 1])
            assert prev_r[i] == reward[i - 1]
    assert not prev_a[0].any() and prev_r[0] == 0
