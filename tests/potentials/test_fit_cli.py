"""The whole ``python -m potentials.fit`` CLI on tiny datasets, for each method, then the
checkpoint through ``gym.make(ID, shaping=...)``."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import confounded_envs
from confounded_envs.checkpoints import load_checkpoint
from confounded_envs.masks import Mask
from confounded_envs.potential import MLPPotential
from potentials.fit import main, parse_args

ID = "ConfoundedHopper-v5-mask2"
TINY = {
    "causal": [
        "--model-epochs",
        "1",
        "--value-epochs",
        "2",
        "--batch-size",
        "128",
        "--hidden",
        "16",
        "--n-alternatives",
        "4",
    ],
    "cql": ["--epochs", "2", "--batch-size", "128", "--hidden", "16"],
    "trex": ["--epochs", "2", "--n-pairs", "64", "--hidden", "16", "--snippet-length", "10"],
}


def _cmd(method, datasets, out, *extra, env=ID):
    ds = [a for d in datasets for a in ("--dataset", d)]
    return [
        "--env",
        env,
        "--method",
        method,
        *ds,
        "--out",
        str(out),
        "--no-progress",
        "--threads",
        "1",
        *TINY[method],
        *extra,
    ]


@pytest.mark.parametrize("method", ["causal", "cql", "trex"])
def test_cli_fit_then_gym_make(method, tiny_levels, tmp_path, capsys):
    out = tmp_path / "ckpt"
    reg = tmp_path / "reg.yaml"
    assert main(_cmd(method, tiny_levels, out, "--register", str(reg))) == 0
    printed = capsys.readouterr().out
    assert "registry.yaml entry" in printed and ID in printed
    meta = json.loads((out / ID / f"{method}.json").read_text())
    assert meta["method"] == method and meta["datasets"] == tiny_levels
    assert meta["mask"] == [2] and meta["obs_dim"] == 10
    assert meta["hyperparameters"]["seed"] == 0
    import torch  # provenance: the versions the fit ran with

    assert meta["versions"]["torch"] == torch.__version__
    assert set(meta["versions"]) >= {"gymnasium", "mujoco", "numpy", "torch"}
    cost = meta["metrics"]["cost"]  # what the fit cost, on which machine
    assert cost["cpu_s"] > 0 and cost["torch_threads"] == 1 and "CPUs" in cost["machine"]
    logs = (out / ID / f"{method}.run").glob("*.csv")
    assert {p.stem: sum(1 for _ in p.open()) - 1 for p in logs} == {
        name: phase["epochs"] for name, phase in cost["phases"].items()
    }
    if method == "causal":  # the constant of shaping="constant", on the committed sample
        assert meta["phi_mean_data"] == "tests/data/hopper_sample.npz"
        obs = np.load(Path(__file__).parents[1] / "data" / "hopper_sample.npz")["obs"]
        pot = MLPPotential(load_checkpoint(out / ID / "causal.safetensors"))
        phi = pot(Mask.create([2], obs_dim=11).split(obs)[0]).astype(np.float64)
        assert meta["phi_mean"] == pytest.approx(float(phi.mean()), rel=1e-12)
        env = gym.make(ID, shaping="constant", checkpoint_dir=out)
        assert env.reset(seed=0)[1]["potential"] == meta["phi_mean"]
        rec = meta["metrics"]["propensity"]  # p's record, for checkpoint_report
        assert rec["n_states"] == meta["metrics"]["n_transitions"]
        assert (
            0 < rec["quantiles"]["0.05"] <= rec["quantiles"]["0.5"] <= rec["quantiles"]["0.95"] < 1
        )
        assert all(0 <= v <= 1 for v in rec["share_at_clamp"].values())
        assert rec["alternatives_clamp"] == meta["hyperparameters"]["alternatives_clamp"] == "mean"
    else:
        assert meta["phi_mean"] is None
    for env in (
        gym.make(ID, shaping=method, checkpoint_dir=out),
        gym.make(ID, shaping=method, registry=reg),
    ):
        obs, info = env.reset(seed=0)
        assert np.isfinite(info["potential"])
        # The env's potential is the fitted network on the agent's (masked) observation.
        net = MLPPotential(load_checkpoint(out / ID / f"{method}.safetensors"))
        assert info["potential"] == pytest.approx(float(net(obs[None])[0]), rel=1e-6, abs=1e-9)
        _, r, *_, info = env.step(env.action_space.sample())
        assert np.isfinite(info["shaping_reward"])
        np.testing.assert_allclose(r, info["original_reward"] + info["shaping_reward"])
    entry = yaml.safe_load(reg.read_text())["checkpoints"][ID][method]
    assert len(entry["sha256"]) == 64
    evaluation = json.loads((out / ID / f"{method}.run" / "evaluation.json").read_text())
    assert evaluation["finite"] and set(evaluation["per_dataset"]) == set(tiny_levels)


def test_register_without_value_feeds_plain_gym_make(tiny_levels, tmp_path):
    out = tmp_path / "ckpt"
    env_id = confounded_envs.register_confounded("Hopper-v5", mask=[4])  # nothing packaged
    with pytest.raises(ValueError, match="python -m potentials.fit"):
        gym.make(env_id, shaping="trex")
    main(_cmd("trex", tiny_levels, out, "--register", env=env_id))
    env = gym.make(env_id, shaping="trex")  # found through the user registry, no arguments
    assert np.isfinite(env.reset(seed=0)[1]["potential"])


def test_rerun_resumes_instead_of_retraining(tiny_levels, tmp_path):
    out = tmp_path / "ckpt"
    main(_cmd("causal", tiny_levels, out))
    log = out / ID / "causal.run" / "phase2_value.csv"
    first = log.read_text()
    weights = (out / ID / "causal.safetensors").read_bytes()
    main(_cmd("causal", tiny_levels, out))
    assert log.read_text() == first
    assert (out / ID / "causal.safetensors").read_bytes() == weights
    assert main(_cmd("causal", tiny_levels, out, "--seed", "1")) == 2


def test_flags_carry_the_method_defaults_and_help():
    _, cfg = parse_args(["--env", ID, "--method", "causal", "--dataset", "x"])
    assert (cfg.batch_size, cfg.gamma, cfg.n_alternatives) == (1028, 0.99, 25)
    assert (cfg.model_epochs, cfg.value_epochs, cfg.target_update_every) == (50, 200, 3)
    assert (cfg.policy_lr, cfg.model_lr, cfg.value_lr, cfg.tau) == (1e-4, 1e-5, 1e-4, 0.005)
    _, cfg = parse_args(["--env", ID, "--method", "cql", "--dataset", "x", "--cql-alpha", "10"])
    assert cfg.cql_alpha == 10.0 and cfg.batch_size == 1028
    with pytest.raises(SystemExit) as e:
        parse_args(["--env", ID, "--method", "nope", "--dataset", "x"])
    assert e.value.code == 2


def test_missing_dataset_is_a_clear_error(minari_tmp, tmp_path, capsys):
    assert main(_cmd("trex", ["confounded/hopper/nothing-v0"], tmp_path)) == 2
    err = capsys.readouterr().err
    assert "confounded/hopper/nothing-v0" in err and "python -m potentials.collect" in err


def test_the_fit_methods_are_the_registrys_fitted_shapings():
    """One owner: potentials.fit fits exactly confounded_envs' FITTED_METHODS (a control
    such as 'constant' is a shaping method that is never fitted)."""
    from confounded_envs.registry import FITTED_METHODS, SHAPING_METHODS
    from potentials.fit import METHOD_SPECS

    assert tuple(METHOD_SPECS) == FITTED_METHODS
    assert set(SHAPING_METHODS) - set(METHOD_SPECS) == {"constant"}
