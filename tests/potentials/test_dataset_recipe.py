"""registry.yaml's dataset recipes: versions in the IDs, collect's defaults, the
commands a missing dataset names, and recipes the registry refuses."""

from __future__ import annotations

from pathlib import Path

import pytest

from confounded_envs.registry import PACKAGE_DIR, RegistryError, load_registry, package_registry
from potentials.collect.cli import recipe_settings
from potentials.minari_io import dataset_id, local_command

LEVELS = ["simple", "medium", "expert"]


def test_every_mujoco_task_has_an_increasing_recipe_and_adroit_none():
    tasks = package_registry().tasks
    for base_id, task in tasks.items():
        if task.requires:  # Adroit: D4RL's data, not ours
            assert task.datasets is None
            continue
        recipe = task.datasets
        assert recipe is not None and list(recipe.target_returns) == LEVELS
        targets = list(recipe.target_returns.values())
        assert targets == sorted(targets) and recipe.steps >= 100_000
        # Every target is above the random policy's return, the simple one included.
        assert targets[0] > task.ref_scores["random"].score, base_id


def test_ids_carry_the_current_version_unless_one_is_given():
    v = package_registry().tasks["Hopper-v5"].datasets.version
    assert dataset_id("Hopper-v5", "expert") == f"confounded/hopper/expert-v{v}"
    assert dataset_id("Hopper-v5", "expert", 0) == "confounded/hopper/expert-v0"
    assert dataset_id("Pendulum-v1", "expert") == "confounded/pendulum/expert-v0"  # no recipe
    assert dataset_id("Hopper-v5", "tiny") == "confounded/hopper/tiny-v0"  # not the recipe's


def test_a_collection_is_the_recipes_version_only_at_the_recipes_targets():
    from potentials.collect.levels import recipe_version

    recipe = package_registry().tasks["Hopper-v5"].datasets
    targets = [recipe.target_returns[lv] for lv in LEVELS]
    assert recipe_version("Hopper-v5", LEVELS, targets) == recipe.version
    # A subset records other episodes (a level's seed is its place in the list).
    assert recipe_version("Hopper-v5", LEVELS[1:], targets[1:]) == 0
    assert recipe_version("Hopper-v5", LEVELS, targets, recording_is_default=False) == 0
    assert recipe_version("Hopper-v5", LEVELS, [t + 1 for t in targets]) == 0
    assert recipe_version("Hopper-v5", LEVELS, None) == 0  # fixed budgets
    assert recipe_version("Hopper-v5", ["a", "b", "c"], targets) == 0
    assert recipe_version("Pendulum-v1", LEVELS, targets) == 0


def test_a_warm_up_or_seed_of_ones_own_is_not_the_recipes_version(tmp_path):
    from potentials.collect.behaviour_sac import DEFAULT_STEPS_PER_LEVEL, _validate

    recipe = package_registry().tasks["Hopper-v5"].datasets
    kw = dict(
        target_returns=[recipe.target_returns[lv] for lv in LEVELS],
        dataset_version=None,
        steps_per_level=DEFAULT_STEPS_PER_LEVEL,
        episodes_per_level=None,
        out_dir=tmp_path,
        checkpoint_every=10_000,
        max_episode_steps=None,
        ref_episodes=100,
    )

    def version(**changed):
        args = {"seed": 0, "learning_starts": None, **changed}
        return _validate("Hopper-v5", LEVELS, None, recipe.steps, **kw, **args).dataset_version

    assert version() == recipe.version
    assert version(learning_starts=500) == 0  # another warm-up: another behaviour policy
    assert version(seed=1) == 0


def test_collect_defaults_follow_the_recipe_and_given_settings_win():
    recipe = package_registry().tasks["Walker2d-v5"].datasets
    got = recipe_settings("Walker2d-v5", LEVELS, None, None, None)
    assert got == {
        "budgets": None,
        "target_returns": [recipe.target_returns[lv] for lv in LEVELS],
        "steps": recipe.steps,
    }
    assert recipe_settings("Walker2d-v5", LEVELS, None, None, 9)["steps"] == 9  # a cap given
    given = recipe_settings("Walker2d-v5", LEVELS, [1, 2, 3], None, None)
    assert given == {"budgets": [1, 2, 3], "target_returns": None, "steps": 120_000}
    # Levels the recipe does not name, or a task without one: the fixed-budget default.
    assert recipe_settings("Walker2d-v5", ["a", "b"], None, None, None)["target_returns"] is None
    assert recipe_settings("Pendulum-v1", LEVELS, None, None, None)["target_returns"] is None


def test_a_missing_dataset_names_the_command_that_makes_its_version():
    v = package_registry().tasks["Ant-v5"].datasets.version
    assert (
        local_command(f"confounded/ant/medium-v{v}") == "python -m potentials.collect --task Ant-v5"
    )
    assert local_command("confounded/hopper/expert-v0") == (
        "python -m potentials.collect --task Hopper-v5 --levels simple,medium,expert "
        "--budgets 10000,40000,120000 --dataset-version 0"
    )
    assert "--budgets 5000,20000,50000" in local_command("confounded/ant/simple-v0")


def test_the_datasets_doc_gives_the_registrys_targets():
    doc = (Path(__file__).parents[2] / "docs" / "datasets.md").read_text()
    for base_id, task in package_registry().tasks.items():
        if task.datasets is None:
            continue
        row = next(ln for ln in doc.splitlines() if ln.startswith(f"| {base_id} |"))
        cells = [c.strip().replace(",", "") for c in row.strip("|").split("|")]
        assert [float(c) for c in cells[1:4]] == list(task.datasets.target_returns.values())
        assert int(cells[4]) == task.datasets.steps
        assert float(cells[5]) == pytest.approx(task.ref_scores["random"].score, abs=0.05)


def test_a_checkpoint_is_judged_on_the_sample_of_its_data_version(tmp_path, monkeypatch):
    from potentials import evaluation_data

    monkeypatch.setattr(evaluation_data, "ROOT", tmp_path)
    (tmp_path / "tests" / "data").mkdir(parents=True)
    for name in ("hopper_sample.npz", "hopper_sample_v1.npz"):
        (tmp_path / "tests" / "data" / name).touch()
    v0 = ["confounded/hopper/simple-v0", "confounded/hopper/expert-v0"]
    v1 = ["confounded/hopper/simple-v1", "confounded/hopper/expert-v1"]
    assert evaluation_data.committed_sample("Hopper-v5", v0).name == "hopper_sample.npz"
    assert evaluation_data.committed_sample("Hopper-v5", v1).name == "hopper_sample_v1.npz"
    assert (
        evaluation_data.committed_sample("Hopper-v5", ["D4RL/x/y-v2"]).name == "hopper_sample.npz"
    )
    assert evaluation_data.committed_sample("Ant-v5", v1) is None  # none committed


def _write(tmp_path: Path, recipe: str) -> Path:
    text = (PACKAGE_DIR / "registry.yaml").read_text()
    old = next(ln for ln in text.splitlines() if ln.startswith("    datasets:"))
    p = tmp_path / "registry.yaml"
    p.write_text(text.replace(old, f"    datasets: {recipe}", 1))
    return p


@pytest.mark.parametrize(
    "recipe, match",
    [
        ("{steps: 10, target_returns: {a: 1}}", "lacks 'version:'"),
        ("{version: 1, steps: 10, target_returns: {a: 5, b: 1}}", "must increase"),
        ("{version: 1, steps: 10, target_returns: {}}", "must increase"),
        ("{version: 1, steps: 0, target_returns: {a: 1}}", "steps > 0"),
        ("{version: x, steps: 10, target_returns: {a: 1}}", "version must be an integer"),
        ("{version: 1, steps: 10, target_returns: {a: high}}", r"target_returns\.a must be"),
    ],
)
def test_bad_recipes_name_the_entry(tmp_path, recipe, match):
    with pytest.raises(RegistryError, match=r"tasks\.Hopper-v5\.datasets.*" + match):
        load_registry(_write(tmp_path, recipe))
