"""``shaping="constant"``: phi = c (default: the causal checkpoint's phi_mean), the alive-bonus
control of docs/benchmark.md, on real Hopper step sequences; its metadata and bad input."""

from __future__ import annotations

import json
import math
from dataclasses import asdict

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import confounded_envs  # noqa: F401
from confounded_envs.checkpoints import CheckpointError, load_checkpoint, save_checkpoint
from confounded_envs.errors import UserError
from confounded_envs.potential import ConstantPotential
from confounded_envs.registry import package_registry
from confounded_envs.testing import write_random_checkpoint

ID = "ConfoundedHopper-v5-mask2"
BETA = 0.1  # registry.yaml: Hopper's causal beta, which constant takes


def _phi_mean() -> float:
    meta = load_checkpoint(package_registry().checkpoints[(ID, "causal")].path).metadata
    assert meta.phi_mean is not None and meta.phi_mean_data == "tests/data/hopper_sample.npz"
    return meta.phi_mean


def _fall(env, seed: int = 0, max_steps: int = 1000):
    """One episode of seeded random actions, to its first termination (a fall)."""
    env.action_space.seed(seed)
    _, info = env.reset(seed=seed)
    steps = [info]
    for _ in range(max_steps):
        *_, term, trunc, info = env.step(env.action_space.sample())
        steps.append({**info, "terminated": term})
        if term or trunc:
            break
    assert steps[-1]["terminated"], "random Hopper episodes fall well before 1000 steps"
    return steps


def test_constant_adds_nothing_per_step_and_minus_beta_c_at_a_fall():
    c = _phi_mean()
    reset, *steps = _fall(gym.make(ID, shaping="constant"))
    assert reset["potential"] == c and len(steps) > 5
    for info in steps[:-1]:
        assert info["potential"] == c and info["shaping_reward"] == 0.0
    assert steps[-1]["potential"] == 0.0  # the terminal rule: phi = 0 at a termination
    assert steps[-1]["shaping_reward"] == pytest.approx(-BETA * c, rel=1e-12)
    assert steps[-1]["shaping_reward"] == pytest.approx(-26.818, abs=1e-3)


def test_with_sacs_gamma_the_constant_is_beta_gamma_minus_one_c_a_step():
    c, gamma = _phi_mean(), 0.99
    _, *steps = _fall(gym.make(ID, shaping="constant", gamma_pbrs=gamma))
    for info in steps[:-1]:
        assert info["shaping_reward"] == pytest.approx(BETA * (gamma - 1) * c, rel=1e-12)
    assert BETA * (1 - gamma) * c == pytest.approx(0.26818, abs=1e-5)  # docs/benchmark.md
    assert steps[-1]["shaping_reward"] == pytest.approx(-BETA * c, rel=1e-12)


def test_gamma_one_shaping_is_the_invariant_one_plus_an_alive_bonus():
    """The algebra of docs/benchmark.md on the causal potential: per step, the shaping
    at gamma_pbrs = 1 minus the one at gamma is beta (1 - gamma) phi(s')."""
    gamma = 0.99
    plain = _fall(gym.make(ID, shaping="causal"), seed=3)
    invariant = _fall(gym.make(ID, shaping="causal", gamma_pbrs=gamma), seed=3)
    assert len(plain) == len(invariant)
    for a, b in zip(plain[1:], invariant[1:], strict=True):
        assert a["potential"] == b["potential"]
        bonus = BETA * (1 - gamma) * a["potential"]
        assert a["shaping_reward"] - b["shaping_reward"] == pytest.approx(bonus, abs=1e-9)
    assert plain[-1]["shaping_reward"] == pytest.approx(-BETA * plain[-2]["potential"])


def test_constant_can_be_given():
    _, *steps = _fall(gym.make(ID, shaping="constant", constant=5.0, beta=2.0))
    assert steps[0]["potential"] == 5.0 and steps[0]["shaping_reward"] == 0.0
    assert steps[-1]["shaping_reward"] == -10.0


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_constant_matches_single_envs(mode):
    """Three sub-envs for 120 steps (falls and resets included): each row's shaping is
    0 or -beta c, as the single env's."""
    c = _phi_mean()
    envs = gym.make_vec(
        ID, 3, vectorization_mode="vector_entry_point", shaping="constant", autoreset_mode=mode
    )
    _, info = envs.reset(seed=0)
    np.testing.assert_array_equal(info["potential"], [c, c, c])
    envs.action_space.seed(0)
    falls = 0
    for _ in range(120):
        _, r, term, _, info = envs.step(envs.action_space.sample())
        expected = np.where(term, -BETA * c, 0.0)
        np.testing.assert_allclose(info["shaping_reward"], expected, rtol=1e-12)
        np.testing.assert_allclose(r, info["original_reward"] + info["shaping_reward"])
        falls += int(term.sum())
    assert falls >= 3


def test_constant_potential_is_batched_and_scalar():
    pot = ConstantPotential(2.5)
    np.testing.assert_array_equal(pot(np.zeros((4, 10))), [2.5] * 4)
    assert pot.row(np.zeros(10)) == 2.5 and pot.source is None


def test_phi_mean_survives_a_save_load_round_trip_and_old_files_load(tmp_path):
    weights = write_random_checkpoint(tmp_path / ID / "causal")
    old = load_checkpoint(weights)
    assert old.metadata.phi_mean is None and old.metadata.phi_mean_data is None
    meta = old.metadata
    meta.phi_mean, meta.phi_mean_data = 12.5, "tests/data/hopper_sample.npz"
    save_checkpoint(tmp_path / "again", old.tensors, meta)
    again = load_checkpoint(tmp_path / "again")
    assert (again.metadata.phi_mean, again.metadata.phi_mean_data) == (12.5, meta.phi_mean_data)
    # A file written before the fields existed (no keys at all) still loads.
    doc = json.loads(weights.with_suffix(".json").read_text())
    del doc["phi_mean"], doc["phi_mean_data"]
    weights.with_suffix(".json").write_text(json.dumps(doc))
    assert load_checkpoint(weights).metadata.phi_mean is None


@pytest.mark.parametrize(
    "phi, data, message",
    [(math.nan, "x", "phi_mean must be a finite number"), (1.0, None, "must name the data")],
)
def test_bad_phi_mean_fields_are_refused(tmp_path, phi, data, message):
    weights = write_random_checkpoint(tmp_path / "c")
    meta = load_checkpoint(weights).metadata
    meta.phi_mean, meta.phi_mean_data = phi, data
    path = weights.with_suffix(".json")
    path.write_text(json.dumps(asdict(meta)))
    with pytest.raises(CheckpointError, match=message):
        load_checkpoint(weights)


def test_causal_checkpoint_without_phi_mean_names_env_and_command(tmp_path):
    write_random_checkpoint(tmp_path / ID / "causal")
    with pytest.raises(UserError) as e:
        gym.make(ID, shaping="constant", checkpoint_dir=tmp_path)
    msg = str(e.value)
    assert "\n" not in msg and ID in msg and "has no phi_mean" in msg
    assert f"python -m potentials.phi_mean {tmp_path / ID / 'causal.safetensors'}" in msg
    # the potential given by hand needs no phi_mean
    env = gym.make(ID, shaping="constant", checkpoint_dir=tmp_path, constant=1.0)
    assert env.reset(seed=0)[1]["potential"] == 1.0


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"shaping": "causal", "constant": 1.0}, "constant=1.0 is the value of shaping='constant'"),
        ({"shaping": None, "constant": 1.0}, "pass shaping='constant' or drop constant="),
        ({"shaping": "constant", "constant": math.inf}, "constant= must be a finite number"),
        ({"shaping": "constant", "constant": "5"}, "constant= must be a finite number"),
        ({"shaping": "constant", "constant": True}, "constant= must be a finite number"),
    ],
)
def test_bad_constant_is_one_line(kwargs, message):
    with pytest.raises(UserError, match=message) as e:
        gym.make(ID, **kwargs)
    assert "\n" not in str(e.value)


def test_the_docs_alive_bonus_is_the_registrys():
    """docs/benchmark.md's figures on Hopper-mask2, from phi_mean and the registry's beta."""
    from pathlib import Path

    beta = package_registry().tasks["Hopper-v5"].beta["causal"]
    bonus = beta * (1 - 0.99) * _phi_mean()
    doc = (Path(__file__).parents[2] / "docs" / "benchmark.md").read_text()
    assert f"phi_mean` is {_phi_mean():.2f}" in doc
    assert f"= {bonus:.3f}` a step: {100 * bonus:.0f}% of Hopper's healthy reward" in doc
    assert f"fall penalty `beta c = {beta * _phi_mean():.1f}`" in doc
