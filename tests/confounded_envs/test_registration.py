"""Registration: the 18 IDs of the paper, entry points, vector modes, user registration."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import confounded_envs
from confounded_envs import register_confounded

# The 18 settings of the paper (Table 1), 0-based dims.
EXPECTED = {
    "Hopper-v5": ["1", "2", "3", "5", "7", "5_6", "1_2_3_4", "7_8_9_10"],
    "HalfCheetah-v5": ["1", "3", "8"],
    "Walker2d-v5": ["6", "8", "10"],
    "Ant-v5": ["13", "16"],
    "AdroitHandDoor-v1": ["1"],
    "AdroitHandRelocate-v1": ["36"],
}
EXPECTED_IDS = [f"Confounded{b}-mask{m}" for b, ms in EXPECTED.items() for m in ms]


def test_exactly_the_paper_ids_are_registered():
    assert confounded_envs.ENV_IDS == EXPECTED_IDS
    assert len(EXPECTED_IDS) == 18
    ours = sorted(
        i
        for i in gym.registry
        if i.startswith("ConfoundedAdroit")
        or (i.startswith("Confounded") and i.split("-mask")[0][10:] in EXPECTED)
    )
    assert set(EXPECTED_IDS) <= set(ours)


@pytest.mark.parametrize("env_id", EXPECTED_IDS)
def test_spec_keeps_base_episode_limit_and_string_entry_point(env_id):
    spec = gym.spec(env_id)
    base = spec.kwargs["base_id"]
    if base.startswith("Adroit"):
        import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)
    assert spec.max_episode_steps == gym.spec(base).max_episode_steps
    assert spec.entry_point == "confounded_envs.registration:make_confounded"
    assert isinstance(spec.vector_entry_point, str)


def test_namespaced_make_in_fresh_process():
    code = (
        "import gymnasium as gym; e = gym.make('confounded_envs:ConfoundedHopper-v5-mask2');"
        "o, _ = e.reset(seed=0); print(o.shape[0], e.spec.max_episode_steps)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["10", "1000"]


@pytest.mark.parametrize("mode", ["sync", "async", "vector_entry_point"])
def test_make_vec_modes(mode):
    envs = gym.make_vec("ConfoundedHopper-v5-mask5_6", num_envs=2, vectorization_mode=mode)
    obs, info = envs.reset(seed=1)
    assert obs.shape == (2, 9)
    obs, *_ = envs.step(envs.action_space.sample())
    assert obs.shape == (2, 9) and np.isfinite(obs).all()
    envs.close()


def test_register_confounded_any_mask():
    env_id = register_confounded("Walker2d-v5", mask=[3])
    assert env_id == "ConfoundedWalker2d-v5-mask3"
    env = gym.make(env_id)
    assert env.observation_space.shape == (16,)
    assert env.spec.max_episode_steps == 1000
    # Order of dims does not matter; the ID is canonical.
    assert register_confounded("Walker2d-v5", mask=[4, 3]) == "ConfoundedWalker2d-v5-mask3_4"
    # A task not in registry.yaml is probed for its observation size.
    assert (
        register_confounded("InvertedPendulum-v5", mask=[0])
        == "ConfoundedInvertedPendulum-v5-mask0"
    )
    assert gym.make("ConfoundedInvertedPendulum-v5-mask0").observation_space.shape == (3,)


@pytest.mark.parametrize(
    "mask, match",
    [
        ([11], r"outside the valid range 0\.\.10"),
        ([2, 2], "repeats"),
        (list(range(11)), "hides all 11"),
        ([], "empty"),
        ([-1], "valid range 0..10"),
    ],
)
def test_bad_masks_name_the_valid_range(mask, match):
    with pytest.raises(ValueError, match=match):
        register_confounded("Hopper-v5", mask=mask)


def test_package_registry_paths_are_relative_to_the_package():
    from confounded_envs.registry import PACKAGE_DIR, package_registry

    reg = package_registry()
    assert reg.source.parent == PACKAGE_DIR
    for entry in reg.checkpoints.values():
        assert entry.path.is_relative_to(PACKAGE_DIR)
        assert entry.path.is_file(), f"registered checkpoint {entry.path} is missing"
        assert entry.sha256 and entry.metadata_sha256


def test_unknown_env_id_is_gymnasium_error():
    with pytest.raises(gym.error.Error, match="ConfoundedHopper-v5-mask4"):
        gym.make("ConfoundedHopper-v5-mask4")


def test_readme_table_lists_every_registered_id_with_its_description():
    from pathlib import Path

    from confounded_envs.registry import package_registry

    readme = (Path(__file__).parents[2] / "README.md").read_text()
    for base, task in package_registry().tasks.items():
        for mask, description in task.masks.items():
            env_id = confounded_envs.confounded_id(base, mask)
            row = next((line for line in readme.splitlines() if f"`{env_id}`" in line), None)
            assert row is not None, f"{env_id} missing from README's table"
            assert description in row and f"| {task.obs_dim - len(mask)} |" in row
            methods = sorted(m for e, m in package_registry().checkpoints if e == env_id)
            listed = row.rstrip(" |").rsplit("|", 1)[1].strip()
            assert listed == (", ".join(methods) if methods else "none (no D4RL data offline)")
            refs = task.ref_scores  # the reference returns, as the registry has them
            sac = f"{refs['sac'].score:.0f}" if "sac" in refs else "not yet"
            assert f"| {refs['random'].score:.1f} / {sac} |" in row


def test_the_id_grammar_lives_in_ids_and_its_old_home_warns():
    import importlib

    from confounded_envs import ids

    assert ids.confounded_id("Hopper-v5", [5, 6]) == "ConfoundedHopper-v5-mask5_6"
    assert ids.parse_confounded_id("ConfoundedHopper-v5-mask5_6") == ("Hopper-v5", (5, 6))
    registry = importlib.import_module("confounded_envs.registry")
    with pytest.warns(DeprecationWarning, match="moved to confounded_envs.ids"):
        assert registry.parse_confounded_id is ids.parse_confounded_id


def test_checkpoints_and_registry_import_no_circle():
    import ast
    from pathlib import Path

    src = Path(__file__).parents[2] / "confounded_envs" / "checkpoints.py"
    imported = {
        node.module
        for node in ast.walk(ast.parse(src.read_text()))
        if isinstance(node, ast.ImportFrom) and node.module
    }
    assert "confounded_envs.registry" not in imported
