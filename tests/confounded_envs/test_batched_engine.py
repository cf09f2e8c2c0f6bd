"""The batched engine end to end on tiny budgets: run folders, independence, resume, bad input."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

import confounded_envs  # noqa: F401
from confounded_envs.benchmark.cli import main
from confounded_envs.benchmark.config import RunConfig, SACConfig
from confounded_envs.benchmark.engines import make_units, run_job, run_unit
from confounded_envs.benchmark.engines.batched.sac import BatchedSAC
from confounded_envs.checkpoints import load_checkpoint
from confounded_envs.errors import UserError
from confounded_envs.testing import assert_same_run, run_record

ENV = "ConfoundedHopper-v5-mask2"
TINY_SAC = SACConfig(batch_size=16, net_arch=[16, 16], buffer_size=2_000, learning_starts=40)
TINY = dict(
    total_steps=150,
    eval_every=50,
    eval_episodes=2,
    snapshot_every=50,
    max_episode_steps=30,
    sac=TINY_SAC,
    engine="batched",
)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _cfg(tmp_path, seed=0, method="none", name="runs", **kw) -> RunConfig:
    settings = {**TINY, "sac": replace(TINY_SAC), **kw}
    return RunConfig(ENV, method, seed, out=str(tmp_path / name), **settings)


def _run_dir(cfg: RunConfig):
    from pathlib import Path

    env = "Hopper-v5" if cfg.method == "full" else ENV
    return Path(cfg.out) / env / cfg.method / f"seed{cfg.seed}"


def _files(cfg: RunConfig) -> dict[str, object]:
    return run_record(_run_dir(cfg))


def test_batched_run_writes_the_protocols_run_folder(tmp_path):
    cfg = _cfg(tmp_path)
    res = run_job(cfg)
    assert res.status == "finished" and res.timesteps == 150
    d = _run_dir(cfg)
    evals = (d / "eval.csv").read_text().splitlines()
    assert [line.split(",")[0] for line in evals[1:]] == ["50", "100", "150"]
    config = json.loads((d / "config.json").read_text())
    assert config["engine"] == "batched" and config["sac"]["policy_frequency"] == 2
    assert config["engine_applied"]["precision_applied"] == "fp32"
    assert "snapshot_truncation" in config["deviations"]
    assert "residual_blocks" in config["deviations"]  # the plain MLP is a deviation
    assert not (d / "buffer").exists()  # deleted when finished
    assert run_job(cfg).status == "skipped"


def test_seed_alone_and_among_others_give_identical_runs(tmp_path):
    alone = _cfg(tmp_path, seed=3, name="alone")
    run_unit([alone])
    among = [_cfg(tmp_path, seed=s, name="among") for s in (0, 3, 5)]
    among.append(_cfg(tmp_path, seed=1, method="causal", name="among"))  # other arm, same size
    results = run_unit(among)
    assert [r.status for r in results] == ["finished"] * 4
    assert_same_run(_files(alone), _files(among[1]))


def test_killed_run_resumes_bit_identically(tmp_path, monkeypatch):
    straight = _cfg(tmp_path, name="straight", keep_buffers=True)
    run_job(straight)
    killed = _cfg(tmp_path, name="killed", keep_buffers=True)
    real = BatchedSAC.update
    calls = {"n": 0}

    def die_mid_way(self, batch):
        calls["n"] += 1
        if calls["n"] == 80:  # step 120: after the snapshot at 100
            raise KeyboardInterrupt
        return real(self, batch)

    monkeypatch.setattr(BatchedSAC, "update", die_mid_way)
    with pytest.raises(KeyboardInterrupt):
        run_job(killed)
    monkeypatch.setattr(BatchedSAC, "update", real)
    res = run_job(killed)
    assert res.resumed_from == 100
    assert_same_run(_files(straight), _files(killed))


def test_extending_a_run_whose_buffer_is_gone_says_so(tmp_path):
    cfg = _cfg(tmp_path)
    run_job(cfg)
    with pytest.raises(UserError, match="replay buffer of this run is gone"):
        run_job(replace(cfg, total_steps=200))


def test_extending_a_kept_buffer_continues(tmp_path):
    cfg = _cfg(tmp_path, keep_buffers=True)
    run_job(cfg)
    first = (_run_dir(cfg) / "eval.csv").read_text()
    res = run_job(replace(cfg, total_steps=200))
    assert res.status == "finished" and res.resumed_from == 150 and res.timesteps == 200
    # The extension appends; and a run of 200 from the start (150 being one of its
    # snapshot steps too) is the same run, bit for bit.
    extended = (_run_dir(cfg) / "eval.csv").read_text()
    assert extended.startswith(first) and [r.split(",")[0] for r in extended.split()[1:]] == [
        "50",
        "100",
        "150",
        "200",
    ]
    straight = _cfg(tmp_path, name="straight", keep_buffers=True, total_steps=200)
    run_job(straight)
    assert_same_run(_files(straight), _files(cfg))


def test_changing_snapshot_every_on_resume_is_refused(tmp_path):
    cfg = _cfg(tmp_path, keep_buffers=True)
    run_job(cfg)
    with pytest.raises(UserError, match="snapshot_every"):
        run_job(replace(cfg, total_steps=200, snapshot_every=25))


def test_units_group_seeds_by_observation_size_and_split_for_workers(tmp_path):
    masked = [_cfg(tmp_path, seed=s) for s in range(5)]
    full = [_cfg(tmp_path, seed=s, method="full") for s in range(2)]
    sb3 = [_cfg(tmp_path, seed=0, engine="sb3", sac=replace(TINY_SAC))]
    units = make_units(masked + full + sb3, workers=1)
    assert sorted(len(u) for u in units) == [1, 2, 5]
    units = make_units(masked, workers=2)
    assert sorted(len(u) for u in units) == [2, 3]
    assert sorted(len(u) for u in make_units(masked, workers=1, max_seeds=2)) == [1, 2, 2]


def test_units_interleave_the_arms_seed_by_seed(tmp_path):
    """Each process gets a mix of arms (in table order): a campaign cut short holds matched
    seeds."""
    jobs = [_cfg(tmp_path, seed=s, method=m) for m in ("constant", "none", "causal")
            for s in range(4)]  # fmt: skip
    units = make_units(jobs, workers=2, max_seeds=6)
    assert [[(c.method, c.seed) for c in u] for u in units] == [
        [("none", 0), ("constant", 0), ("causal", 0), ("none", 1), ("constant", 1), ("causal", 1)],
        [("none", 2), ("constant", 2), ("causal", 2), ("none", 3), ("constant", 3), ("causal", 3)],
    ]


def test_control_arms_share_the_masked_process_and_train_batched(tmp_path):
    """constant and causal-invariant see the masked observation: one process with none;
    full (the base task's observation) gets its own."""
    from confounded_envs.registry import package_registry

    arms = ["none", "constant", "causal-invariant"]
    cfgs = [_cfg(tmp_path, method=m) for m in [*arms, "full"]]
    units = make_units(cfgs, workers=1)
    assert sorted([c.method for c in u] for u in units) == [["full"], arms]
    for unit in units:
        assert [r.status for r in run_unit(unit)] == ["finished"] * len(unit)
    applied = {c.method: json.loads((_run_dir(c) / "config.json").read_text()) for c in cfgs}
    causal = package_registry().checkpoints[(ENV, "causal")]
    constant = applied["constant"]["applied"]
    # c is the packaged causal checkpoint's phi_mean, as its metadata records it.
    phi_mean = load_checkpoint(causal.path).metadata.phi_mean
    assert constant["constant"] == phi_mean and constant["beta"] == 0.1
    assert constant["gamma_pbrs"] == 1.0 and constant["potential_sha256"] == causal.sha256
    invariant = applied["causal-invariant"]["applied"]
    assert invariant["gamma_pbrs"] == 0.99 and invariant["potential_sha256"] == causal.sha256
    assert applied["full"]["applied"] == {"shaped": False}
    for c in cfgs:
        lines = (_run_dir(c) / "eval.csv").read_text().splitlines()
        assert [line.split(",")[0] for line in lines[1:]] == ["50", "100", "150"]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--engine", "batched", "--shaping", "framestack"], "framestack' runs on --engine sb3"),
        (["--engine", "sb3", "--policy-frequency", "2"], "--policy-frequency 2 needs --engine"),
        (["--engine", "sb3", "--precision", "bf16"], "--precision bf16 needs --engine batched"),
        (["--engine", "batched", "--residual-blocks", "2", "--net-arch", "64,32"], "one hidden"),
    ],
)
def test_bad_engine_settings_fail_before_training(tmp_path, capsys, argv, message):
    code = main(["run", "--env", ENV, "--steps", "100", "--out", str(tmp_path), *argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())  # nothing was trained or written


def test_engine_auto_is_batched_but_sb3_for_framestack():
    from confounded_envs.benchmark.cli import engines_for

    assert engines_for("auto", ["none", "causal"]) == {"batched": ["none", "causal"]}
    assert engines_for("auto", ["none", "framestack"]) == {
        "batched": ["none"],
        "sb3": ["framestack"],
    }
    assert engines_for("sb3", ["none", "framestack"]) == {"sb3": ["none", "framestack"]}


def test_engine_auto_plans_batched_jobs_and_sb3_for_framestack(tmp_path, monkeypatch):
    from confounded_envs.benchmark import executors

    planned = []
    monkeypatch.setattr(executors, "run_jobs", lambda jobs, *a, **k: planned.extend(jobs) or [])
    argv = ["run", "--env", ENV, "--shaping", "none,framestack", "--no-preflight",
            "--engine", "auto", "--steps", "100", "--learning-starts", "10",
            "--out", str(tmp_path)]  # fmt: skip
    assert main(argv) == 0
    engines = {c.method: (c.engine, c.sac.policy_frequency) for c in planned}
    assert engines == {"none": ("batched", 2), "framestack": ("sb3", 1)}


def test_a_run_folder_trained_by_another_process_is_refused(tmp_path):
    from confounded_envs.benchmark.runner import JobContext, prepare_job

    cfg = _cfg(tmp_path)
    first = prepare_job(cfg)
    assert isinstance(first, JobContext)
    try:
        with pytest.raises(UserError, match="being trained by another process"):
            prepare_job(cfg)
    finally:
        first.close()
    second = prepare_job(cfg)  # released
    assert isinstance(second, JobContext)
    second.close()
