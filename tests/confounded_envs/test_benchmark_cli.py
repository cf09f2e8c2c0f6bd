"""The benchmark CLI on bad input: one ``error:`` line and exit 2, Ctrl-C exit 130, help text."""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import time

import pytest

from confounded_envs.benchmark import executors, plan
from confounded_envs.benchmark.cli import PROG, build_parser, main
from confounded_envs.benchmark.config import RunConfig, check_arm
from confounded_envs.benchmark.envs import make_env
from confounded_envs.benchmark.plan import plan_jobs, preflight
from confounded_envs.errors import UserError

ENV = "ConfoundedHopper-v5-mask2"


def _rc(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as e:  # argparse's usage errors
        return int(e.code or 0)


@pytest.fixture
def no_training(monkeypatch):
    """Fail the test if a job would start; returns what run_jobs was given otherwise."""
    given: list = []

    def run_jobs(jobs, *args, **kwargs):
        given.append(jobs)
        return []

    monkeypatch.setattr(executors, "run_jobs", run_jobs)
    return given


def _run(*extra: str, env: str = ENV) -> list[str]:
    return ["run", "--env", env, "--no-preflight", *extra]


@pytest.mark.parametrize(
    "argv",
    [
        _run("--seeds", "0/abc"),
        _run("--seeds", "0"),
        _run("--seeds", "-1,2"),
        _run("--steps", "-5"),
        _run("--eval-every", "0"),
        _run("--eval-episodes", "x"),
        _run("--workers", "0"),
        _run(env="NoSuchEnv-v0"),
        _run(env="ConfoundedHopper-v5-mask99"),
        _run(env="Hopper-v5"),
        _run("--shaping", "nonsense"),
        _run("--shaping", "none,lstm"),
        _run("--gamma-pbrs", "2"),
        _run("--shaping", "causal-invariant", "--gamma-pbrs", "1"),
        _run("--beta", "nan"),
        _run("--learning-starts", "-1"),
        _run("--policy-lr", "0"),
        _run("--net-arch", "256,abc"),
        _run("--net-arch", "64,,64"),
        ["summarize", "NO_SUCH_DIR", "--no-plots"],
        ["summarize", ".", "--window", "0"],
        ["summarize", ".", "--confidence", "2"],
        ["summarize", ".", "--confidence", "1"],
        ["summarize", ".", "--reps", "-3"],
        ["summarize", ".", "--max-steps", "0"],
        ["summarize", ".", "--budgets", "30k"],
        ["summarize", ".", "--ref-scores", "NO_SUCH_FILE.json"],
    ],
    ids=lambda argv: " ".join(argv[1:] if argv[0] == "summarize" else argv[2:]),
)
def test_bad_input_is_one_error_line_and_exit_2(argv, capsys, no_training, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # "." is an empty results tree
    assert _rc(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"{PROG} {argv[0]}: error: ")
    assert not no_training


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (_run("--steps", "-5"), "--steps: must be an integer > 0, got '-5'"),
        (_run("--seeds", "0/abc"), "argument --seeds: '0/abc': give a positive count"),
        (_run(env="NoSuchEnv-v0"), "unknown env 'NoSuchEnv-v0'; registered confounded IDs: Conf"),
        (_run(env="Hopper-v5"), "not a confounded env ID: method 'none' trains on a masked"),
        (_run("--shaping", "nonsense"), "unknown method 'nonsense'; choose from none, causal"),
        (_run("--device", "tpu"), "argument --device: 'tpu' is not a torch device"),
        (
            _run("--shaping", "none,causal-invariant", "--gamma-pbrs", "0.99"),
            "--gamma-pbrs 0.99 cannot be given with method causal-invariant: that arm sets "
            "gamma_pbrs to SAC's gamma (0.99)",
        ),
        (["summarize", "NO_SUCH_DIR"], "NO_SUCH_DIR: no such results directory"),
        (["summarize", ".", "--confidence", "2"], "must be a number in (0, 1), got '2'"),
        (["summarize", ".", "--ref-minari", "no/such-v0"], "--ref-minari no/such-v0: no local"),
    ],
)
def test_the_error_line_says_what_to_fix(argv, says, capsys, no_training, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _rc(argv)
    assert says in capsys.readouterr().err


def test_the_real_entry_point_prints_no_traceback(tmp_path):
    for argv in (["run", "--env", ENV, "--steps", "-5"], ["summarize", str(tmp_path / "none")]):
        out = subprocess.run(
            [sys.executable, "-m", "confounded_envs.benchmark", *argv],
            capture_output=True,
            text=True,
        )
        assert out.returncode == 2, out.stderr
        assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr
        assert out.stderr.startswith(f"{PROG} {argv[0]}: error: ")


# -- env IDs and arms ---------------------------------------------------------------------
def test_a_base_task_is_refused_for_every_method_but_full(tmp_path):
    with pytest.raises(UserError, match="ConfoundedHopper-v5-mask2") as e:
        plan_jobs(["Hopper-v5"], ["none"], [0], RunConfig("", "none", 0, out=tmp_path))
    assert "only 'full'" in str(e.value)
    (job,) = plan_jobs(["Hopper-v5"], ["full"], [0], RunConfig("", "none", 0, out=tmp_path))
    assert job.env_id == "Hopper-v5"
    with pytest.raises(UserError, match="unknown env 'NoSuchTask-v0'"):
        plan_jobs(["NoSuchTask-v0"], ["full"], [0], RunConfig("", "none", 0, out=tmp_path))


@pytest.mark.parametrize(
    "make",
    [
        lambda m: RunConfig(env_id=ENV, method=m, seed=0),
        lambda m: make_env(ENV, m),
        lambda m: plan_jobs([ENV], [m], [0]),
        check_arm,
    ],
    ids=["RunConfig", "make_env", "plan_jobs", "check_arm"],
)
def test_one_arm_check_everywhere(make):
    with pytest.raises(UserError, match=r"unknown method 'lstm'; choose from none, causal"):
        make("lstm")


def test_arm_names_display_names_and_order_agree():
    from confounded_envs.benchmark.config import ARMS, DISPLAY, METHOD_ORDER, order_methods
    from confounded_envs.registry import SHAPING_METHODS

    assert set(ARMS) == set(DISPLAY) == set(METHOD_ORDER) and len(METHOD_ORDER) == len(ARMS)
    assert set(SHAPING_METHODS) < set(ARMS)  # every shaping is an arm ("constant" too)
    assert order_methods(["causal", "constant", "none", "causal-invariant"]) == [
        "none", "constant", "causal-invariant", "causal",
    ]  # fmt: skip


def test_invariant_arm_takes_sacs_gamma_and_refuses_another(tmp_path):
    from confounded_envs.benchmark.config import SACConfig
    from confounded_envs.wrappers import PotentialShapedReward

    (job,) = plan_jobs(
        [ENV], ["causal-invariant"], [0], RunConfig("", "none", 0, out=tmp_path, gamma_pbrs=1.0)
    )
    assert job.gamma_pbrs == 0.99
    cfg = RunConfig(ENV, "causal-invariant", 0, sac=SACConfig(gamma=0.95))
    assert cfg.gamma_pbrs == 0.95
    with pytest.raises(UserError, match="sets gamma_pbrs to SAC's gamma"):
        RunConfig(ENV, "causal-invariant", 0, gamma_pbrs=0.5)
    env = make_env(ENV, "causal-invariant")
    while not isinstance(env, PotentialShapedReward):
        env = env.env
    assert env.gamma == 0.99 and env.potential.metadata.method == "causal"


def test_preflight_builds_each_train_env_once(monkeypatch, tmp_path):
    built: list[RunConfig] = []

    class Env:
        def close(self) -> None:
            pass

    monkeypatch.setattr(plan, "make_train_env", lambda cfg: built.append(cfg) or Env())
    jobs = plan_jobs(
        [ENV],
        ["none", "framestack"],
        [0, 1, 2],
        RunConfig("", "none", 0, frame_stack=3, out=tmp_path),
    )
    preflight(jobs)
    assert [(c.method, c.frame_stack) for c in built] == [("none", 3), ("framestack", 3)]


# -- warnings -----------------------------------------------------------------------------
def test_a_warm_up_that_covers_the_budget_is_warned_about(capsys, no_training, tmp_path):
    with pytest.warns(UserWarning, match="--learning-starts 5000 >= --steps 3000.*never trains"):
        plan_jobs([ENV], ["none"], [0], RunConfig("", "none", 0, total_steps=3000, out=tmp_path))
    assert main(_run("--steps", "3000", "--out", str(tmp_path))) == 0
    err = capsys.readouterr().err.splitlines()
    assert err == [
        f"{PROG} run: warning: --learning-starts 5000 >= --steps 3000: SAC takes only random "
        "warm-up steps and never trains; lower --learning-starts or raise --steps"
    ]
    assert main(_run("--steps", "3000", "--learning-starts", "100", "--out", str(tmp_path))) == 0
    assert capsys.readouterr().err == ""
    assert len(no_training) == 2  # warned, not refused


# -- Ctrl-C -------------------------------------------------------------------------------
def test_ctrl_c_during_run_says_how_to_resume_and_exits_130(monkeypatch, capsys, tmp_path):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(executors, "run_unit", interrupted)
    assert main(_run("--out", str(tmp_path))) == 130
    err = capsys.readouterr().err
    assert f"{PROG} run: interrupted; rerun the same command to resume" in err
    assert "Traceback" not in err


@pytest.mark.slow
def test_ctrl_c_stops_parallel_workers_quietly_and_exits_130(tmp_path):
    """A real Ctrl-C (SIGINT to the process group) in the middle of two worker processes."""
    out, log = tmp_path / "runs", tmp_path / "stderr.txt"
    argv = _run("--seeds", "2", "--steps", "20000", "--eval-every", "200", "--out", str(out))
    argv += ["--eval-episodes", "1", "--max-episode-steps", "50", "--workers", "2"]
    with log.open("w") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "confounded_envs.benchmark", *argv],
            stdout=subprocess.DEVNULL,
            stderr=err,
            start_new_session=True,  # its own process group, as a terminal gives it
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
        try:
            deadline = time.monotonic() + 120
            while "step 400:" not in log.read_text() and time.monotonic() < deadline:
                time.sleep(0.2)
            os.killpg(proc.pid, signal.SIGINT)
            rc = proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
    text = log.read_text()
    assert rc == 130 and "Traceback" not in text
    assert f"{PROG} run: interrupted; rerun the same command to resume" in text


def test_local_workers_leave_ctrl_c_to_the_main_process():
    code = (
        "import os, signal, time\n"
        "from confounded_envs.benchmark.executors import _ignore_sigint\n"
        "_ignore_sigint()\n"
        "os.kill(os.getpid(), signal.SIGINT)\n"
        "time.sleep(0.5)\n"
        "print('still running')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert (out.returncode, out.stdout, out.stderr) == (0, "still running\n", "")


# -- help ---------------------------------------------------------------------------------
def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


@pytest.mark.parametrize("command", ["run", "summarize"])
def test_every_flag_has_help_and_defaults_show_only_where_there_is_one(command):
    parser = _subparsers()[command]
    undocumented = [a.dest for a in parser._actions if not a.help]
    assert undocumented == []
    text = build_parser().format_help() + parser.format_help()
    assert "``" not in text and "(default: None)" not in text and "(default: False)" not in text
    flat = " ".join(parser.format_help().split())
    if command == "run":
        for flag in ("--eval-every EVAL_EVERY evaluate", "--gamma-pbrs GAMMA_PBRS PBRS"):
            assert flag in flat
        for shown in ("(default: 5000)", "(default: 1.0)", "(default: 0.0003)", "(default: 5)"):
            assert shown in flat
        assert "--env ENV confounded env ID(s), comma-separated or repeated (e.g." in flat
        env_help = flat.split("--env ENV")[1].split("--shaping")[0]
        assert "(default" not in env_help  # required
    else:
        assert "(default: 0.95)" in flat and "(default: 10)" in flat


def test_run_flags_are_the_config_fields_with_their_docs_as_help():
    """Each RunConfig/SACConfig field with a flag shows its doc as help and takes its
    range's type; the fields without one are the listed few."""
    from dataclasses import fields

    from confounded_envs.benchmark import cli
    from confounded_envs.benchmark.config import SACConfig
    from confounded_envs.config_fields import argtype, field_docs, help_text

    by_dest = {a.dest: a for a in _subparsers()["run"]._actions}
    for cls, skip in ((RunConfig, cli._RUN_NO_FLAG), (SACConfig, cli._SAC_NO_FLAG)):
        docs = field_docs(cls)
        for f in fields(cls):
            if f.name in skip:
                assert f.name not in by_dest
                continue
            action = by_dest[f.name]
            assert action.help and action.help.startswith(help_text(docs[f.name])), f.name
            if f.name in cls.RANGES:
                assert action.type is argtype(cls.RANGES[f.name]), f.name
    assert by_dest["total_steps"].option_strings == ["--steps"]
    assert by_dest["net_arch"].option_strings == ["--net-arch"]


def test_run_defaults_are_the_configs_defaults(no_training, tmp_path, monkeypatch):
    from confounded_envs.benchmark.config import SACConfig

    monkeypatch.chdir(tmp_path)
    assert main(_run("--seeds", "1")) == 0
    out = str((tmp_path / "runs" / "bench").resolve())
    # every default is the config's, but the engine: the CLI's "auto" picks batched here
    assert no_training == [[RunConfig(ENV, "none", 0, out=out, engine="batched")]]
    no_training.clear()
    flags = ["--steps", "300", "--eval-every", "100", "--net-arch", "64,64", "--q-lr", "1e-4"]
    flags += ["--engine", "batched", "--precision", "bf16", "--policy-frequency", "3"]
    flags += ["--gamma-pbrs", "0.9", "--keep-buffers", "--tensorboard-log", "tb", "--seeds", "1"]
    monkeypatch.setattr("confounded_envs.benchmark.tensorboard.check_log_dir", lambda d: None)
    assert main(_run(*flags)) == 0
    sac = SACConfig(net_arch=[64, 64], q_lr=1e-4, policy_frequency=3)
    want = RunConfig(ENV, "none", 0, total_steps=300, eval_every=100, gamma_pbrs=0.9, out=out,
                     sac=sac, engine="batched", precision="bf16", keep_buffers=True,
                     tensorboard_log=str((tmp_path / "tb").resolve()))  # fmt: skip
    assert no_training == [[want]]


@pytest.mark.parametrize(
    ("env_id", "says"),
    [
        ("FrozenLake-v1", "FrozenLake-v1 has observation space Discrete(16)"),
        ("MountainCar-v0", "MountainCar-v0 has action space Discrete(3)"),
    ],
)
def test_a_task_sac_cannot_train_is_a_user_error_before_training(env_id, says, tmp_path):
    """SAC needs Box observations and actions: one error naming the space, not an
    AssertionError traceback from the env wrapper or from SB3 in every job."""
    (job,) = plan_jobs(
        [env_id], ["full"], [0], RunConfig("", "none", 0, out=tmp_path, total_steps=10)
    )
    with pytest.raises(UserError, match=rf"{re.escape(says)}.*SAC"):
        preflight([job])
