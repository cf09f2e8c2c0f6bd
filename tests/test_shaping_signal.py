"""benchmarks/shaping_signal.py and the batched engine's policy loader, on tiny batched runs."""

from __future__ import annotations

import csv
import importlib.util
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from confounded_envs.benchmark.config import RunConfig, SACConfig
from confounded_envs.benchmark.engines import run_unit
from confounded_envs.benchmark.engines.batched.policy import BatchedPolicy, to_env
from confounded_envs.benchmark.envs import _find_shaper, make_env, make_eval_env
from confounded_envs.benchmark.evaluation import eval_index_of, eval_seeds, evaluate_policy
from confounded_envs.benchmark.policies import load_policy
from confounded_envs.errors import UserError

_spec = importlib.util.spec_from_file_location(
    "shaping_signal", Path(__file__).parents[1] / "benchmarks" / "shaping_signal.py"
)
assert _spec and _spec.loader
signal = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(signal)

ENV = "ConfoundedHopper-v5-mask2"
STEPS = 30  # episode cap of the runs and of the scoring episodes


@pytest.fixture(scope="module")
def tree(tmp_path_factory) -> Path:
    """Tiny batched runs: none and constant seed 0 (one process), full seed 0."""
    root = tmp_path_factory.mktemp("runs")
    sac = dict(batch_size=16, net_arch=[16, 16], buffer_size=1_000, learning_starts=40)
    kw = dict(
        total_steps=120, eval_every=60, eval_episodes=2, snapshot_every=60,
        max_episode_steps=STEPS, engine="batched", out=str(root),
    )  # fmt: skip
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CONFIG_HOME", str(root / "xdg"))
        mp.setenv("XDG_CACHE_HOME", str(root / "xdg-cache"))
        for methods in (("none", "constant"), ("full",)):
            unit = [RunConfig(ENV, m, 0, sac=SACConfig(**sac), **kw) for m in methods]
            assert [r.status for r in run_unit(unit)] == ["finished"] * len(unit)
    torch.set_num_threads(before)
    return root


def _run(root: Path, method: str) -> Path:
    return root / ("Hopper-v5" if method == "full" else ENV) / method / "seed0"


@pytest.mark.parametrize("method", ["none", "full"])
def test_loaded_policy_is_the_engines_deterministic_policy(tree, method):
    run = _run(tree, method)
    policy = load_policy(run)
    assert policy.engine == "batched" and policy.timesteps == 120
    inner = policy.act
    assert isinstance(inner, BatchedPolicy)
    env = make_eval_env(ENV, method, max_episode_steps=STEPS)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(5, policy.obs_dim)).astype(np.float32)
    batch = inner.sac.act(torch.from_numpy(obs)[None], deterministic=True)[0].numpy()
    for o, b in zip(obs, batch, strict=True):
        got = policy(o)
        assert env.action_space.contains(got)
        one = inner.sac.act(torch.from_numpy(o)[None, None], deterministic=True)[0, 0].numpy()
        np.testing.assert_array_equal(got, to_env(one, env.action_space))
        np.testing.assert_allclose(got, to_env(b, env.action_space), atol=1e-6)
    # The snapshot at 120 holds the weights the engine's final evaluation (at 120) used:
    # replaying those episodes gives the returns eval.csv recorded.
    rows = list(csv.reader((run / "eval.csv").open()))
    last = dict(zip(rows[0], rows[-1], strict=True))
    assert int(last["timesteps"]) == 120
    seeds = eval_seeds(0, eval_index_of(120, 60), 2)
    returns = evaluate_policy(policy, env, seeds=seeds)
    np.testing.assert_allclose(returns, [float(last["return_0"]), float(last["return_1"])])


def test_no_snapshot_and_unknown_engine_are_one_line_each(tree, tmp_path):
    bad = tmp_path / "runs"
    shutil.copytree(tree, bad)
    none = _run(bad, "none")
    shutil.rmtree(none / "snapshot")
    with pytest.raises(UserError, match="no snapshot") as err:
        load_policy(none)
    assert "\n" not in str(err.value)
    full = _run(bad, "full")
    cfg = json.loads((full / "config.json").read_text())
    (full / "config.json").write_text(json.dumps({**cfg, "engine": "jax"}))
    with pytest.raises(UserError, match="unknown engine 'jax'"):
        load_policy(full)


def test_full_agent_plays_its_own_task_scored_on_the_masked_view(tree):
    policy = load_policy(_run(tree, "full"))
    scored = make_env(ENV, "causal", max_episode_steps=STEPS)
    own = make_eval_env(ENV, "full", max_episode_steps=STEPS)
    mask = signal.mask_of(scored)
    assert mask.obs_dim == policy.obs_dim == 11 and mask.dims == (2,)
    tr = signal.rollout(policy, scored, 1, view=signal.full_view(mask))
    # The same episode on the full agent's own env: same true reward step by step, and
    # phi is the causal potential of the masked observation.
    obs, _ = own.reset(seed=signal.SEED_BASE)
    states, rewards, done = [], [], False
    while not done:
        states.append(obs)
        obs, r, term, trunc, _ = own.step(policy(obs))
        rewards.append(r)
        done = term or trunc
    np.testing.assert_allclose(tr.reward, rewards)
    shaper = _find_shaper(scored)
    assert shaper is not None
    phi = shaper.potential(np.asarray(states)[:, mask.visible])
    np.testing.assert_allclose(tr.phi, phi, rtol=1e-5)


def _table(path: Path) -> list[dict[str, str]]:
    lines = [line for line in path.read_text().splitlines() if line.startswith("| ")]
    cells = [[c.strip() for c in line.strip("|").split(" | ")] for line in lines]
    return [dict(zip(cells[0], c, strict=True)) for c in cells[1:]]


def test_main_writes_a_row_per_run(tree, tmp_path, capsys):
    out = tmp_path / "signal.md"
    argv = [str(tree), "--env", ENV, "--episodes", "1", "--max-episode-steps", str(STEPS)]
    signal.main([*argv, "--out", str(out)])
    rows = _table(out)
    assert [(r["trained with"], r["seed"]) for r in rows] == [
        ("full", "0"), ("none", "0"), ("constant", "0"),
    ]  # fmt: skip
    assert [r["arm"] for r in rows] == ["Full State SAC", "SAC Baseline", "Constant PBRS"]
    scored = {r["trained with"]: r["scored with"] for r in rows}
    causal = "causal (beta 0.1, gamma_pbrs 1)"  # Hopper's causal beta, the paper's gamma_pbrs
    assert scored["full"] == causal + " of the masked obs"
    assert scored["none"] == scored["constant"] == causal
    assert all(r["snapshot step"] == "120" for r in rows)

    own = tmp_path / "own.md"
    signal.main([*argv, "--own", "--out", str(own)])
    rows = {r["trained with"]: r for r in _table(own)}
    assert rows["constant"]["scored with"].startswith("constant (beta 0.1, gamma_pbrs 1, c ")
    assert rows["constant"]["phi mean +- std"].endswith("+- 0.0")
    assert rows["none"]["scored with"] == causal
    assert rows["full"]["scored with"] == causal + " of the masked obs"
    assert "own potential" in own.read_text()


def test_main_reports_folders_it_cannot_score_and_goes_on(tree, tmp_path, capsys):
    bad = tmp_path / "runs"
    shutil.copytree(tree, bad)
    shutil.rmtree(_run(bad, "constant") / "snapshot")
    out = tmp_path / "signal.md"
    argv = [str(bad), "--env", ENV, "--episodes", "1", "--max-episode-steps", str(STEPS)]
    signal.main([*argv, "--out", str(out)])
    printed = capsys.readouterr().out
    assert sum(line.startswith("skipped: ") for line in printed.splitlines()) == 1
    assert "constant/seed0: no snapshot" in printed
    assert [r["trained with"] for r in _table(out)] == ["full", "none"]
    assert "not scored:" in out.read_text()
    shutil.rmtree(bad / ENV)
    shutil.rmtree(bad / "Hopper-v5")
    with pytest.raises(SystemExit, match="no run with a snapshot"):
        signal.main(argv)


def test_own_scores_causal_invariant_at_sacs_gamma():
    scorer = signal.Scorer(ENV, "causal", own=True, max_episode_steps=STEPS)
    try:
        env, arm = scorer.env_for(RunConfig(ENV, "causal-invariant", 0, engine="batched"))
        assert signal.label(arm, env, False) == "causal-invariant (beta 0.1, gamma_pbrs 0.99)"
        env, arm = scorer.env_for(RunConfig(ENV, "full", 0, engine="batched"))
        assert signal.label(arm, env, True) == "causal (beta 0.1, gamma_pbrs 1) of the masked obs"
    finally:
        scorer.close()


def test_sb3_runs_still_load(tmp_path):
    sac = SACConfig(batch_size=16, net_arch=[16, 16], buffer_size=1_000, learning_starts=40)
    cfg = RunConfig(
        ENV, "none", 1, total_steps=60, eval_every=60, eval_episodes=1, snapshot_every=60,
        max_episode_steps=STEPS, out=str(tmp_path), sac=sac,
    )  # fmt: skip
    assert run_unit([cfg])[0].status == "finished"
    policy = load_policy(tmp_path / ENV / "none" / "seed1")
    assert policy.engine == "sb3" and policy.timesteps == 60 and policy.obs_dim == 10
    env = make_eval_env(ENV, max_episode_steps=STEPS)
    assert env.action_space.contains(policy(env.reset(seed=0)[0]))
    # SB3's final model is the one its last evaluation ran: replaying it gives eval.csv's.
    rows = list(csv.reader((tmp_path / ENV / "none" / "seed1" / "eval.csv").open()))
    last = dict(zip(rows[0], rows[-1], strict=True))
    returns = evaluate_policy(policy, env, seeds=eval_seeds(1, eval_index_of(60, 60), 1))
    np.testing.assert_allclose(returns, [float(last["return_0"])], rtol=1e-6)


def test_residual_nets_load_too(tmp_path):
    sac = SACConfig(batch_size=16, net_arch=[16], residual_blocks=1, buffer_size=1_000,
                    learning_starts=40)  # fmt: skip
    cfg = RunConfig(
        ENV, "none", 2, total_steps=80, eval_every=80, eval_episodes=1, snapshot_every=80,
        max_episode_steps=STEPS, engine="batched", out=str(tmp_path), sac=sac,
    )  # fmt: skip
    assert run_unit([cfg])[0].status == "finished"
    run = tmp_path / ENV / "none" / "seed2"
    policy = load_policy(run)
    env = make_eval_env(ENV, max_episode_steps=STEPS)
    returns = evaluate_policy(policy, env, seeds=eval_seeds(2, 1, 1))
    rows = list(csv.reader((run / "eval.csv").open()))
    assert float(rows[-1][rows[0].index("return_0")]) == pytest.approx(returns[0], rel=1e-12)
