"""The benchmark's light parts: configs, seeds, eval envs, evaluation, result files, job plans."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import confounded_envs  # noqa: F401
from confounded_envs.benchmark import (
    ResultWriter,
    RunConfig,
    SACConfig,
    eval_index_of,
    eval_seeds,
    evaluate_policy,
    make_eval_env,
)
from confounded_envs.benchmark.config import MAX_TRAIN_SEED, parse_list, parse_seeds
from confounded_envs.benchmark.evaluation import resume_seed
from confounded_envs.benchmark.plan import plan_jobs, preflight
from confounded_envs.wrappers import PotentialShapedReward

ENV = "ConfoundedHopper-v5-mask2"


def test_imports_stay_light():
    code = (
        "import sys, confounded_envs; assert 'confounded_envs.benchmark' not in sys.modules; "
        "import confounded_envs.benchmark; "
        "print(sorted({m.split('.')[0] for m in sys.modules} & "
        "{'torch', 'stable_baselines3', 'pandas', 'matplotlib', 'rliable', 'ray'}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_sac_defaults_are_the_papers_online_hyperparameters():
    c = SACConfig()
    assert (c.batch_size, c.policy_lr, c.q_lr, c.ent_coef) == (512, 3e-4, 1e-3, 0.2)
    assert (c.gamma, c.tau, c.train_freq, c.gradient_steps) == (0.99, 0.005, 1, 1)
    assert (c.target_update_interval, c.net_arch) == (1, [256, 256])


def test_run_config_validates_and_round_trips(tmp_path):
    with pytest.raises(ValueError, match="unknown method"):
        RunConfig(ENV, "ppo", 0)
    with pytest.raises(ValueError, match="seed"):
        RunConfig(ENV, "none", MAX_TRAIN_SEED)
    cfg = RunConfig(ENV, "causal", 3, total_steps=10, sac=SACConfig(batch_size=7))
    ResultWriter(tmp_path, ENV, "causal", 3).save_config(cfg.to_dict())
    back = RunConfig.from_dict(
        json.loads((tmp_path / ENV / "causal" / "seed3" / "config.json").read_text())
    )
    assert back == cfg and back.sac.batch_size == 7
    # A larger budget is the same run; other settings are not.
    assert (
        RunConfig(ENV, "causal", 3, total_steps=99, sac=SACConfig(batch_size=7)).identity()
        == cfg.identity()
    )
    assert RunConfig(ENV, "causal", 3, eval_every=7).identity() != cfg.identity()
    with pytest.warns(DeprecationWarning, match="ResultWriter.save_config"):
        cfg.save(tmp_path / "old.json")  # the old name still works for one release
    assert RunConfig.from_dict(json.loads((tmp_path / "old.json").read_text())) == cfg


def test_parse_helpers():
    assert parse_list(["none,causal", "full"]) == ["none", "causal", "full"]
    assert parse_seeds("3") == [0, 1, 2] and parse_seeds("4,9") == [4, 9]


def test_eval_seeds_are_fixed_and_disjoint_from_training_seeds():
    a = eval_seeds(0, 3, 10)
    assert a == eval_seeds(0, 3, 10)
    assert len(set(a)) == 10 and all(MAX_TRAIN_SEED <= s < 2**32 for s in a)
    assert a != eval_seeds(0, 4, 10) and a != eval_seeds(1, 3, 10)
    assert all(0 <= resume_seed(s, t) < MAX_TRAIN_SEED for s in range(3) for t in (0, 5000))
    assert eval_index_of(5000, 5000) == 1 and eval_index_of(5001, 5000) == 2


def test_eval_envs_are_unshaped_with_the_training_observations():
    env = make_eval_env(ENV, "causal")  # no checkpoint needed: evaluation never shapes
    assert env.observation_space.shape == (10,)
    assert not any(isinstance(w, PotentialShapedReward) for w in _wrappers(env))
    assert make_eval_env(ENV, "full").observation_space.shape == (11,)
    assert make_eval_env(ENV, "framestack", frame_stack=3).observation_space.shape == (30,)


def _wrappers(env):
    while isinstance(env, gym.Wrapper):
        yield env
        env = env.env


def test_evaluate_policy_is_reproducible_and_scores_the_true_reward():
    env = make_eval_env(ENV, max_episode_steps=20)

    def policy(obs):
        return np.tanh(obs[:3])

    r1 = evaluate_policy(policy, env, n_episodes=2, run_seed=0, eval_index=1)
    r2 = evaluate_policy(policy, env, n_episodes=2, run_seed=0, eval_index=1)
    assert r1.shape == (2,) and np.array_equal(r1, r2)
    shaped = gym.make(ENV, shaping=lambda o: 100.0 * o[0], beta=1.0, max_episode_steps=20)
    assert np.allclose(evaluate_policy(policy, shaped, n_episodes=2, run_seed=0, eval_index=1), r1)


def test_result_writer_format_and_truncate(tmp_path):
    w = ResultWriter(tmp_path, ENV, "my_algo", seed=2)
    assert w.dir == tmp_path / ENV / "my_algo" / "seed2"
    w.write_eval(100, [1.0, 3.0])
    w.write_eval(200, [2.0, 2.0])
    w.write_train_episode(150, 0, 5.0, 10, 6.0)
    rows = list(csv.reader(w.eval_path.open()))
    assert rows[0] == ["timesteps", "mean_return", "std_return", "return_0", "return_1"]
    assert [float(x) for x in rows[1]] == [100, 2.0, 1.0, 1.0, 3.0]
    with pytest.raises(ValueError, match="columns"):
        w.write_eval(300, [1.0, 2.0, 3.0])
    w.truncate(100)
    assert w.last_eval_timesteps() == 100 and w.count_train_episodes() == 0


def test_plan_dedupes_full_runs_across_masks(tmp_path):
    jobs = plan_jobs(
        [ENV, "ConfoundedHopper-v5-mask1"],
        ["none", "full"],
        [0, 1],
        RunConfig("", "none", 0, out=tmp_path),
    )
    assert len(jobs) == 2 * 2 + 2
    assert all(j.out == str(tmp_path.resolve()) for j in jobs)
    with pytest.raises(ValueError, match="unknown method"):
        plan_jobs([ENV], ["lstm"], [0])


def test_plan_jobs_takes_a_run_config_template(tmp_path):
    template = RunConfig(
        "", "none", 0, total_steps=300, out=str(tmp_path), sac=SACConfig(q_lr=1e-4)
    )
    jobs = plan_jobs([ENV], ["none", "causal"], [3], template)
    assert [(j.env_id, j.method, j.seed) for j in jobs] == [(ENV, "none", 3), (ENV, "causal", 3)]
    assert {(j.total_steps, j.sac.q_lr, j.out) for j in jobs} == {(300, 1e-4, str(tmp_path))}
    assert template.seed == 0  # the template is not changed


def test_plan_jobs_keyword_settings_still_work_with_a_deprecation_warning(tmp_path):
    with pytest.warns(DeprecationWarning, match="pass the shared settings as a RunConfig"):
        old = plan_jobs([ENV], ["none"], [0, 1], total_steps=300, out=tmp_path)
    assert old == plan_jobs(
        [ENV], ["none"], [0, 1], RunConfig("", "none", 0, total_steps=300, out=tmp_path)
    )


def test_a_jobs_run_folder_has_one_owner(tmp_path):
    from confounded_envs.benchmark.runner import JobResult, run_dir_of

    full = RunConfig(ENV, "full", 2, out=str(tmp_path))
    assert run_dir_of(full) == tmp_path / "Hopper-v5" / "full" / "seed2"  # the base task's
    masked = RunConfig(ENV, "causal", 0, out=str(tmp_path))
    assert run_dir_of(masked) == tmp_path / ENV / "causal" / "seed0"
    for cfg in (full, masked):
        assert JobResult.of(cfg, "skipped").run_dir == str(run_dir_of(cfg))


def test_preflight_names_the_fit_command_for_a_missing_potential(tmp_path):
    jobs = plan_jobs([ENV], ["cql"], [0], RunConfig("", "none", 0, checkpoint_dir=tmp_path))
    with pytest.raises(ValueError, match="potentials.fit"):
        preflight(jobs)
