"""The runner on tiny budgets: every kind of method, both executors, resume and skip, the lrs."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

import confounded_envs  # noqa: F401
from confounded_envs.benchmark.cli import main
from confounded_envs.benchmark.config import RunConfig, SACConfig
from confounded_envs.benchmark.engines import run_job
from confounded_envs.benchmark.envs import make_train_env
from confounded_envs.benchmark.executors import run_jobs
from confounded_envs.benchmark.plan import plan_jobs
from confounded_envs.benchmark.runner import refuse_other_versions, versions
from confounded_envs.benchmark.split_lr_sac import SplitLRSAC, make_sac
from confounded_envs.checkpoints import CheckpointMetadata, save_checkpoint
from confounded_envs.resume import MixedResumeError

ENV = "ConfoundedHopper-v5-mask2"
# Small learner, short episodes: each run takes a second or two on one core.
TINY_SAC = SACConfig(batch_size=32, net_arch=[32, 32], buffer_size=2_000, learning_starts=50)
TINY = dict(
    total_steps=200,
    eval_every=100,
    eval_episodes=2,
    snapshot_every=100,
    max_episode_steps=30,
    sac=TINY_SAC,
)


@pytest.fixture
def checkpoint_dir(tmp_path):
    """A tiny 'causal' potential for ENV, laid out as potentials.fit --out writes it."""
    rng = np.random.default_rng(0)
    tensors = {
        "v0.0.weight": rng.normal(size=(8, 10)),
        "v0.0.bias": np.zeros(8),
        "v0.1.weight": rng.normal(size=(1, 8)),
        "v0.1.bias": np.zeros(1),
    }
    meta = CheckpointMetadata(
        method="causal",
        env_id=ENV,
        base_id="Hopper-v5",
        mask=[2],
        obs_dim=10,
        base_obs_dim=11,
        network={"heads": ["v0"], "reduce": "mean"},
        obs_mean=[0.0] * 10,
        obs_std=[1.0] * 10,
        reward_normalisation={},
        gamma=0.99,
        phi_mean=1.5,  # the c of the 'constant' arm
        phi_mean_data="test",
    )
    directory = tmp_path / "ckpts"
    save_checkpoint(directory / ENV / "causal", tensors, meta)
    return directory


def _eval(run_dir) -> pd.DataFrame:
    return pd.read_csv(run_dir / "eval.csv")


@pytest.mark.parametrize(
    "method", ["none", "causal", "constant", "causal-invariant", "full", "framestack"]
)
def test_runner_trains_and_evaluates_each_method(tmp_path, checkpoint_dir, method):
    cfg = RunConfig(
        ENV, method, 0, out=str(tmp_path / "runs"), checkpoint_dir=str(checkpoint_dir), **TINY
    )
    res = run_job(cfg)
    assert res.status == "finished" and res.timesteps == 200
    env_dir = "Hopper-v5" if method == "full" else ENV
    run_dir = tmp_path / "runs" / env_dir / method / "seed0"
    assert str(run_dir) == res.run_dir
    ev = _eval(run_dir)
    assert list(ev["timesteps"]) == [100, 200]
    assert list(ev.columns) == ["timesteps", "mean_return", "std_return", "return_0", "return_1"]
    assert np.allclose(ev["mean_return"], ev[["return_0", "return_1"]].mean(axis=1))
    train = pd.read_csv(run_dir / "train.csv")
    assert len(train) > 0 and train["timesteps"].is_monotonic_increasing
    saved = json.loads((run_dir / "config.json").read_text())
    assert saved["sac"]["q_lr"] == 1e-3 and saved["method"] == method
    if method in ("causal", "causal-invariant"):
        # Trained on the shaped reward (paper's beta for Hopper), logged with the true one.
        assert saved["applied"]["beta"] == 0.1 and saved["applied"]["potential_sha256"]
        assert not np.allclose(train["return"], train["shaped_return"])
        gamma = 0.99 if method == "causal-invariant" else 1.0  # invariant: SAC's gamma
        assert saved["applied"]["gamma_pbrs"] == saved["gamma_pbrs"] == gamma
    elif method == "constant":
        # phi = c = 1.5: an episode's shaping is 0, or -beta c when it ended in a fall.
        assert saved["applied"]["constant"] == 1.5 and saved["applied"]["beta"] == 0.1
        gap = train["shaped_return"] - train["return"]
        assert np.all(np.isclose(gap, 0.0, atol=1e-5) | np.isclose(gap, -0.15, atol=1e-5))
    else:
        assert saved["applied"] == {"shaped": False}
        assert np.allclose(train["return"], train["shaped_return"])


def _buffer(run_dir) -> dict[str, np.ndarray]:
    """A kept batched-engine buffer's fields, in the order added."""
    chunks = sorted((run_dir / "buffer").glob("*.npz"), key=lambda f: int(f.stem.split("-")[0]))
    data = [np.load(f) for f in chunks]
    return {k: np.concatenate([d[k] for d in data]) for k in data[0].files}


def _buffer_rewards(run_dir) -> tuple[np.ndarray, np.ndarray]:
    """A kept batched-engine buffer's rewards and terminations, in the order added."""
    buf = _buffer(run_dir)
    return buf["reward"], buf["terminated"]


@pytest.mark.parametrize("method", ["constant", "causal"])
def test_batched_engine_learns_from_the_shaped_reward(tmp_path, checkpoint_dir, method):
    # What the learner sees, not what the log says: the replay buffer's rewards. The
    # warm-up's 50 steps take uniform actions from the seed's own stream, so every arm
    # visits the same states there, and the arms' rewards differ by the shaping alone.
    runs = tmp_path / "runs"
    for m in ("none", method):
        cfg = RunConfig(ENV, m, 0, out=str(runs), checkpoint_dir=str(checkpoint_dir),
                        engine="batched", keep_buffers=True, **TINY)  # fmt: skip
        assert run_job(cfg).status == "finished"
    base, _ = _buffer_rewards(runs / ENV / "none" / "seed0")
    # The unshaped arm's buffer holds the true reward: its episodes' logged returns.
    train = pd.read_csv(runs / ENV / "none" / "seed0" / "train.csv")
    end = int(train["timesteps"].iloc[-1])
    assert base[:end].sum() == pytest.approx(train["return"].sum(), rel=1e-5)
    shaped, terminated = _buffer_rewards(runs / ENV / method / "seed0")
    warm = TINY_SAC.learning_starts
    gap, falls = shaped[:warm] - base[:warm], terminated[:warm].astype(bool)
    if method == "constant":
        # phi = c = 1.5 (gamma_pbrs 1): 0 a step, -beta c at a fall (phi = 0 there).
        assert falls.any()
        np.testing.assert_allclose(gap[falls], -0.15, atol=1e-5)
        np.testing.assert_allclose(gap[~falls], 0.0, atol=1e-5)
    else:
        # beta (phi(s') - phi(s)) with the fixture's network on the stored observations.
        from confounded_envs.checkpoints import load_checkpoint
        from confounded_envs.potential import MLPPotential

        buf = _buffer(runs / ENV / method / "seed0")
        phi = MLPPotential(load_checkpoint(checkpoint_dir / ENV / "causal.safetensors"))
        phi_next = np.where(falls, 0.0, phi(buf["next_obs"][:warm]))
        want = 0.1 * (phi_next - phi(buf["obs"][:warm]))
        assert np.abs(want).max() > 1e-3  # a state-dependent potential moves it
        np.testing.assert_allclose(gap, want, rtol=1e-4, atol=1e-4)


def test_critic_and_actor_learning_rates(tmp_path):
    cfg = RunConfig(ENV, "none", 0, max_episode_steps=30)
    env = make_train_env(cfg)
    model = make_sac(replace(cfg.sac, learning_starts=10, buffer_size=100), env, seed=0)

    def lrs(m):
        return (m.actor.optimizer.param_groups[0]["lr"], m.critic.optimizer.param_groups[0]["lr"])

    assert lrs(model) == (3e-4, 1e-3)
    model.learn(20)  # train() ran: SB3 would reset both optimizers to one lr here
    assert model._n_updates > 0 and lrs(model) == (3e-4, 1e-3)
    assert model.ent_coef_optimizer is None and float(model.ent_coef_tensor) == pytest.approx(0.2)
    model.save(tmp_path / "m.zip")
    loaded = SplitLRSAC.load(tmp_path / "m.zip", env=env)
    loaded.learn(5, reset_num_timesteps=False)
    assert lrs(loaded) == (3e-4, 1e-3)


@pytest.mark.slow
def test_resume_continues_from_the_snapshot_and_skips_finished_runs(
    tmp_path, monkeypatch, stop_sb3_before_snapshot
):
    cfg = RunConfig(ENV, "none", 0, out=str(tmp_path), keep_buffers=True, **TINY)
    run_dir = tmp_path / ENV / "none" / "seed0"
    assert run_job(cfg).status == "finished"
    first = _eval(run_dir)

    longer = replace(cfg, total_steps=300)
    res = run_job(longer)
    assert (res.status, res.resumed_from, res.timesteps) == ("finished", 200, 300)
    ev = _eval(run_dir)
    assert list(ev["timesteps"]) == [100, 200, 300]
    pd.testing.assert_frame_equal(ev.iloc[:2], first)  # the first 200 steps were not redone
    assert json.loads((run_dir / "snapshot" / "state.json").read_text())["timesteps"] == 300
    assert run_job(longer).status == "skipped"

    # Stopped after logging the evaluation at 400 but before its snapshot: the rerun
    # drops that row and continues from the snapshot at 300.
    restore = stop_sb3_before_snapshot(400)
    with pytest.raises(KeyboardInterrupt):
        run_job(replace(cfg, total_steps=500))
    assert list(_eval(run_dir)["timesteps"]) == [100, 200, 300, 400]
    restore()
    res = run_job(replace(cfg, total_steps=500))
    assert (res.resumed_from, res.timesteps) == (300, 500)
    assert list(_eval(run_dir)["timesteps"]) == [100, 200, 300, 400, 500]
    train = pd.read_csv(run_dir / "train.csv")
    assert train["episode"].tolist() == list(range(len(train)))

    with pytest.raises(ValueError, match="other settings"):
        run_job(replace(cfg, total_steps=600, eval_episodes=1))

    # A new machine's pip picked another mujoco: the run is not continued under it.
    saved = json.loads((run_dir / "config.json").read_text())
    saved["versions"]["mujoco"] = "0.0.1"
    (run_dir / "config.json").write_text(json.dumps(saved))
    with pytest.raises(ValueError, match=r"mujoco 0\.0\.1 then, .* pip install mujoco==0\.0\.1$"):
        run_job(replace(cfg, total_steps=600))
    assert list(_eval(run_dir)["timesteps"]) == [100, 200, 300, 400, 500]  # nothing redone


def test_refuse_other_versions_names_the_change_and_the_pin(tmp_path):
    now = versions()
    refuse_other_versions(tmp_path, {**now, "git": "elsewhere"})  # own code: not a change
    with pytest.raises(MixedResumeError, match=r"numpy 1\.0 then, .*pip install numpy==1\.0$"):
        refuse_other_versions(tmp_path, {**now, "numpy": "1.0"})
    with pytest.raises(MixedResumeError, match="mujoco absent then"):
        refuse_other_versions(tmp_path, {k: v for k, v in now.items() if k != "mujoco"})


@pytest.mark.slow
def test_cli_local_executor_runs_jobs_in_parallel_processes(tmp_path, capsys):
    out = tmp_path / "runs"
    argv = [
        "run",
        "--env",
        ENV,
        "--shaping",
        "none",
        "--seeds",
        "2",
        "--steps",
        "100",
        "--eval-every",
        "100",
        "--eval-episodes",
        "1",
        "--out",
        str(out),
        "--workers",
        "2",
        "--learning-starts",
        "50",
        "--batch-size",
        "32",
        "--net-arch",
        "32,32",
        "--buffer-size",
        "500",
        "--max-episode-steps",
        "30",
    ]
    assert main(argv) == 0
    for seed in (0, 1):
        assert (out / ENV / "none" / f"seed{seed}" / "done.json").is_file()
    assert main(argv) == 0
    assert capsys.readouterr().out.count("skipped") == 2


@pytest.mark.slow
def test_ray_executor(tmp_path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        jobs = plan_jobs(
            [ENV], ["none", "full"], [0], RunConfig("", "none", 0, out=tmp_path, **TINY)
        )
        results = run_jobs(jobs, executor="ray", progress=False)
    finally:
        ray.shutdown()
    assert sorted((r.env, r.status) for r in results) == [
        ("ConfoundedHopper-v5-mask2", "finished"),
        ("Hopper-v5", "finished"),
    ]
    assert list(_eval(tmp_path / "Hopper-v5" / "full" / "seed0")["timesteps"]) == [100, 200]


def test_ray_executor_without_ray_says_what_to_install(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ImportError, match=r"confounded-envs\[ray\]"):
        run_jobs([], executor="ray")


def test_runs_leave_no_sb3_log_folder(tmp_path, monkeypatch):
    """SB3's default logger would make SB3_LOGDIR (default /tmp/SB3-<time>) per learn."""
    logdir = tmp_path / "sb3-default-log"
    monkeypatch.setenv("SB3_LOGDIR", str(logdir))
    res = run_job(RunConfig(ENV, "none", 0, out=str(tmp_path / "runs"), **TINY))
    assert res.status == "finished" and not logdir.exists()


def test_sb3_deletes_a_finished_runs_buffer_and_refuses_to_extend_without_it(tmp_path):
    cfg = RunConfig(ENV, "none", 0, out=str(tmp_path), **TINY)
    res = run_job(cfg)
    snapshot = tmp_path / ENV / "none" / "seed0" / "snapshot"
    assert res.status == "finished" and (snapshot / "model.zip").is_file()
    assert not (snapshot / "replay_buffer.pkl").exists()
    with pytest.raises(ValueError, match="replay buffer of this run is gone"):
        run_job(replace(cfg, total_steps=300))
