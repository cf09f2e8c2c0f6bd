"""Bad input on the env side (issue 16): each mistake a user can make is one clear error.

A shared mechanism is tested once, then each case briefly (parametrized).
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import confounded_envs  # noqa: F401  (registers the IDs)
from confounded_envs import (
    CheckpointError,
    MaskObservation,
    NonFinitePotentialError,
    PotentialShapedReward,
    RegistryError,
    UserError,
    VectorPotentialShapedReward,
    register_confounded,
)
from confounded_envs.checkpoints import load_checkpoint, sha256_file
from confounded_envs.registry import (
    CHECKPOINTS_ENV_VAR,
    REGISTRY_ENV_VAR,
    CheckpointNotFoundError,
    add_checkpoint_entry,
    find_checkpoint,
    load_registry,
)
from confounded_envs.testing import write_random_checkpoint
from confounded_envs.wrappers.mask_observation import box_1d

ID = "ConfoundedHopper-v5-mask2"


@pytest.fixture(autouse=True)
def _no_user_sources(tmp_path, monkeypatch):
    """Keep the machine's own registry and env variables out of these tests."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "xdg"))
    monkeypatch.delenv(REGISTRY_ENV_VAR, raising=False)
    monkeypatch.delenv(CHECKPOINTS_ENV_VAR, raising=False)


# --- 1. non-finite potentials -------------------------------------------------------------


class _NanAfter:
    """A potential that is finite for ``n`` calls, then ``value``."""

    def __init__(self, n: int, value: float):
        self.n, self.value, self.calls = n, value, 0

    def __call__(self, obs: np.ndarray) -> float:
        self.calls += 1
        return self.value if self.calls > self.n else float(obs[0])


def test_non_finite_potential_names_env_step_and_observation():
    env = gym.make(ID, shaping=_NanAfter(3, math.nan))
    obs, _ = env.reset(seed=0)
    env.step(env.action_space.sample())
    env.step(env.action_space.sample())
    with pytest.raises(
        NonFinitePotentialError, match=rf"{ID}: .* is nan at step 3 .*observation \["
    ):
        env.step(env.action_space.sample())
    assert isinstance(NonFinitePotentialError("x"), UserError)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_potential_at_reset_single_and_vector(value):
    with pytest.raises(NonFinitePotentialError, match=rf"{ID}: .* at step 0"):
        gym.make(ID, shaping=lambda o: value).reset(seed=0)
    vec = gym.make_vec(ID, 2, vectorization_mode="vector_entry_point", shaping=lambda o: value)
    with pytest.raises(NonFinitePotentialError, match=rf"{ID} \(sub-env 0\): .* at step 0"):
        vec.reset(seed=0)


def test_vector_non_finite_potential_names_the_sub_env_and_its_step():
    calls = {"n": 0}

    def potential(obs: np.ndarray) -> np.ndarray:  # batched: row 1 goes NaN on the 3rd call
        calls["n"] += 1
        out = obs[:, 0].astype(np.float64)
        if calls["n"] == 3:
            out[1] = math.nan
        return out

    potential.batched = True  # type: ignore[attr-defined]
    vec = gym.make_vec(ID, 2, vectorization_mode="vector_entry_point", shaping=potential)
    vec.reset(seed=0)
    vec.step(vec.action_space.sample())
    with pytest.raises(NonFinitePotentialError, match=r"\(sub-env 1\): .* at step 2"):
        vec.step(vec.action_space.sample())


def _edit_json(weights: Path, **fields) -> Path:
    meta = weights.with_suffix(".json")
    data = json.loads(meta.read_text())
    data.update(fields)
    meta.write_text(json.dumps(data))  # json writes NaN/Infinity literals, as a bug would
    return meta


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("obs_std", [0.0] * 10, r"obs_std must be finite and > 0, but entries \[0, 1"),
        ("obs_std", [1.0] * 9 + [math.nan], r"obs_std must be finite and > 0, but entries \[9\]"),
        ("obs_mean", [math.inf] + [0.0] * 9, r"obs_mean must be finite, .* \(NaN or inf in the"),
        ("reward_normalisation", {"mean": 0.0, "std": 0.0}, r"reward_normalisation\.std is 0"),
        ("reward_normalisation", {"mean": math.nan, "std": 1.0}, r"reward_normalisation\.mean"),
    ],
)
def test_non_finite_or_zero_statistics_are_refused(tmp_path, field, value, match):
    w = write_random_checkpoint(tmp_path / "c")
    meta = _edit_json(w, **{field: value})
    with pytest.raises(CheckpointError, match=match) as e:
        load_checkpoint(w)
    assert str(meta) in str(e.value)
    with pytest.raises(CheckpointError, match=match):  # and so gym.make never shapes with it
        gym.make(ID, shaping=str(w))


# --- 2. out-of-range arguments and missing sources -----------------------------------------


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"beta": math.nan}, r"beta \(the PBRS scale\) must be a finite number, got nan"),
        ({"beta": math.inf}, "beta .* finite"),
        ({"beta": "big"}, "must be numbers"),
        ({"gamma_pbrs": 2}, r"gamma_pbrs \(the PBRS discount\) must be in \[0, 1\], got 2"),
        ({"gamma_pbrs": -0.1}, r"gamma_pbrs .* \[0, 1\]"),
        ({"gamma_pbrs": math.nan}, r"gamma_pbrs .* \[0, 1\]"),
    ],
)
def test_pbrs_arguments_out_of_range(kwargs, match):
    with pytest.raises(UserError, match=match):
        gym.make(ID, shaping=lambda o: 0.0, **kwargs)
    with pytest.raises(UserError, match=match):  # checked even when nothing is shaped
        gym.make(ID, **kwargs)
    with pytest.raises(UserError, match=match):
        gym.make_vec(ID, 2, vectorization_mode="vector_entry_point", **kwargs)


def test_wrappers_check_their_arguments_too():
    with pytest.raises(UserError, match="gamma_pbrs"):
        PotentialShapedReward(gym.make("Hopper-v5"), lambda o: 0.0, gamma=1.5)
    with pytest.raises(UserError, match="beta"):
        VectorPotentialShapedReward(gym.make_vec("Hopper-v5", 2), lambda o: 0.0, beta=math.nan)


def test_missing_checkpoints_directory_in_env_var_warns(tmp_path, monkeypatch):
    missing = tmp_path / "no-such-dir"
    monkeypatch.setenv(CHECKPOINTS_ENV_VAR, str(missing))
    with pytest.warns(UserWarning, match=rf"\${CHECKPOINTS_ENV_VAR} lists {missing}, which is not"):
        env = gym.make(ID, shaping="causal")
    # It fell back to the packaged potential, which the warning says.
    assert env.get_wrapper_attr("potential").source.is_relative_to(
        confounded_envs.registry.PACKAGE_DIR
    )


def test_existing_checkpoints_directory_does_not_warn(tiny_checkpoint_dir, monkeypatch):
    monkeypatch.setenv(CHECKPOINTS_ENV_VAR, str(tiny_checkpoint_dir))
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        entry = find_checkpoint(ID, "causal")
    assert entry is not None and entry.path == tiny_checkpoint_dir / ID / "causal.safetensors"


def test_missing_registry_file_in_env_var_is_an_error(tmp_path, monkeypatch):
    missing = tmp_path / "nope.yaml"
    monkeypatch.setenv(REGISTRY_ENV_VAR, str(missing))
    with pytest.raises(FileNotFoundError, match=rf"\${REGISTRY_ENV_VAR} names .*{missing}"):
        gym.make(ID, shaping="causal")
    monkeypatch.delenv(REGISTRY_ENV_VAR)
    with pytest.raises(FileNotFoundError, match=rf"registry= names .*{missing}, which does not"):
        gym.make(ID, shaping="causal", registry=missing)


# --- 3. observation spaces that cannot be masked --------------------------------------------


class _SpaceEnv(gym.Env):
    """A do-nothing env with the given observation space."""

    def __init__(self, space: gym.Space):
        self.observation_space = space
        self.action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


SPACES = {
    "Discrete": gym.spaces.Discrete(4),
    "Tuple": gym.spaces.Tuple((gym.spaces.Discrete(2), gym.spaces.Discrete(3))),
    "Dict": gym.spaces.Dict({"a": gym.spaces.Box(-1, 1, (3,))}),
    "Box2D": gym.spaces.Box(-1, 1, (4, 4)),
}


@pytest.mark.parametrize("name", SPACES)
def test_register_confounded_needs_a_1d_box(name):
    base = f"BadSpace{name}-v0"
    if base not in gym.registry:
        gym.register(base, entry_point=_SpaceEnv, kwargs={"space": SPACES[name]})
    with pytest.raises(UserError, match=rf"{base} has observation space .* needs a 1-D Box"):
        register_confounded(base, mask=[0])
    assert f"Confounded{base}-mask0" not in gym.registry


def test_box_1d_is_the_check_of_both_mask_wrappers():
    assert box_1d(gym.spaces.Box(-1, 1, (3,)), "x").shape == (3,)
    with pytest.raises(UserError, match="needs a 1-D Box"):
        MaskObservation(_SpaceEnv(SPACES["Dict"]), mask=[0])
    vec = gym.vector.SyncVectorEnv([lambda: _SpaceEnv(SPACES["Box2D"])])
    with pytest.raises(UserError, match="vector env .* needs a 1-D Box"):
        confounded_envs.VectorMaskObservation(vec, mask=[0])


# --- 4. registry files ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, match",
    [
        ("checkpoints: {a: [1, 2\n", r"is not valid YAML at line \d+, column \d+"),
        ("- a\n- b\n", r"the top level must be a mapping"),
        ("checkpoints: [1]\n", r"checkpoints must be a mapping"),
        (f"checkpoints: {{{ID}: {{causal: some/file}}}}\n", rf"checkpoints\.{ID}\.causal must be"),
        (f"checkpoints: {{{ID}: {{causal: {{sha256: ab}}}}}}\n", r"causal lacks 'path:'"),
        (f"checkpoints: {{{ID}: [causal]}}\n", rf"checkpoints\.{ID} must be a mapping"),
    ],
)
def test_bad_registry_file_names_the_file_and_entry(tmp_path, text, match):
    reg = tmp_path / "reg.yaml"
    reg.write_text(text)
    with pytest.raises(RegistryError, match=match) as e:
        gym.make(ID, shaping="causal", registry=reg)
    assert str(reg) in str(e.value) and "<unicode string>" not in str(e.value)
    with pytest.raises(RegistryError, match=match):  # the writer refuses to extend it, too
        add_checkpoint_entry(reg, ID, "causal", Path("x.safetensors"))


@pytest.mark.parametrize(
    "task, match",
    [
        ({"max_episode_steps": 1000}, r"tasks\.Hopper-v5 lacks 'obs_dim:'"),
        ({"obs_dim": "11", "max_episode_steps": 1000}, r"tasks\.Hopper-v5\.obs_dim must be an int"),
        ({"obs_dim": 11, "max_episode_steps": 1, "beta": [1]}, r"tasks\.Hopper-v5\.beta must be"),
        ({"obs_dim": 11, "max_episode_steps": 1, "masks": {"x": "y"}}, r"masks\.x is not a mask"),
    ],
)
def test_bad_task_entry_names_the_field(tmp_path, task, match):
    reg = tmp_path / "reg.yaml"
    reg.write_text(yaml.safe_dump({"tasks": {"Hopper-v5": task}}))
    with pytest.raises(RegistryError, match=match):
        load_registry(reg)


def test_user_registry_with_tasks_is_refused(tiny_checkpoint_dir, tmp_path):
    reg = tmp_path / "reg.yaml"
    add_checkpoint_entry(reg, ID, "causal", tiny_checkpoint_dir / ID / "causal.safetensors")
    data = yaml.safe_load(reg.read_text())
    data["tasks"] = {"Hopper-v5": {"obs_dim": 11, "max_episode_steps": 1000, "beta": {"causal": 7}}}
    reg.write_text(yaml.safe_dump(data))
    with pytest.raises(RegistryError, match=r"'tasks:' section.*register_confounded.*beta="):
        gym.make(ID, shaping="causal", registry=reg)
    # The same file without tasks: is a user registry like any other.
    del data["tasks"]
    reg.write_text(yaml.safe_dump(data))
    assert gym.make(ID, shaping="causal", registry=reg).get_wrapper_attr("beta") == 0.1


# --- 5. checkpoint files ------------------------------------------------------------------


def test_checkpoint_json_syntax_error_names_the_file(tmp_path):
    w = write_random_checkpoint(tmp_path / "c")
    meta = w.with_suffix(".json")
    meta.write_text(meta.read_text()[:-10])
    with pytest.raises(CheckpointError, match=rf"{meta} is not valid JSON \(line \d+, column"):
        load_checkpoint(w)


@pytest.mark.parametrize(
    "fields, match",
    [
        ({"obs_mean": [0.0] * 7}, r"field obs_mean has 7 entries but obs_dim is 10"),
        ({"obs_dim": "10"}, r"field obs_dim must be a positive integer, got '10'"),
        ({"mask": "2"}, r"field mask must be a list of integers"),
        ({"network": {"heads": []}}, r"field network must be an object with a non-empty 'heads'"),
        ({"gamma": 1.5}, r"field gamma must be in \[0, 1\]"),
        ({"method": None}, r"field method must be a string"),
        # a potential fitted on other hidden dims than its env ID says: same sizes, wrong dims
        ({"mask": [3]}, r"env_id ConfoundedHopper-v5-mask2 means .* mask \[2\], but .* mask \[3\]"),
        ({"base_id": "Walker2d-v5"}, r"means base task Hopper-v5 .* base_id Walker2d-v5"),
        ({"base_obs_dim": 12}, r"obs_dim 10 \+ 1 hidden dims != base_obs_dim 12"),
        ({"mask": [2, 2]}, r"mask \[2, 2\] must list distinct dims"),
        ({"mask": [11]}, r"mask \[11\] must list distinct dims in \[0, base_obs_dim=11\)"),
        ({"versions": {"torch": 2}}, r"field versions must map library names to version"),
        ({"versions": ["torch"]}, r"field versions must map library names to version"),
    ],
)
def test_checkpoint_metadata_structure_names_the_field(tmp_path, fields, match):
    w = write_random_checkpoint(tmp_path / "c")
    meta = _edit_json(w, **fields)
    with pytest.raises(CheckpointError, match=match) as e:
        load_checkpoint(w)
    assert str(meta) in str(e.value)


def test_metadata_that_is_not_an_object_is_refused(tmp_path):
    w = write_random_checkpoint(tmp_path / "c")
    w.with_suffix(".json").write_text("[1, 2]")
    with pytest.raises(CheckpointError, match="must be a JSON object, got list"):
        load_checkpoint(w)


def test_corrupted_safetensors_header_names_the_file(tmp_path):
    w = write_random_checkpoint(tmp_path / "c")
    _edit_json(w, weights_sha256="")  # blank the hash, so only the reader can notice
    blob = bytearray(w.read_bytes())
    blob[8:20] = b"{not a head!"
    w.write_bytes(bytes(blob))
    with pytest.raises(CheckpointError, match=rf"{w} is not a readable safetensors file"):
        load_checkpoint(w)


def test_nan_weights_and_missing_tensors_name_the_file(tmp_path):
    from safetensors.numpy import load_file, save_file

    w = write_random_checkpoint(tmp_path / "c")
    _edit_json(w, weights_sha256="")
    tensors = load_file(str(w))
    tensors["v0.0.weight"][0, 0] = np.nan
    save_file(tensors, str(w))
    with pytest.raises(CheckpointError, match=r"tensor 'v0\.0\.weight' holds NaN"):
        load_checkpoint(w)
    del tensors["v0.0.weight"]
    save_file(tensors, str(w))
    with pytest.raises(CheckpointError, match=rf"{w}: its tensors do not form the network"):
        gym.make(ID, shaping=str(w))


# --- 6. the vector entry point ---------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"num_envs": 2, "vectorization": "threads"}, r"vectorization must be one of \['sync'"),
        ({"num_envs": 0}, "num_envs must be an integer >= 1, got 0"),
        ({"num_envs": 2, "autoreset_mode": "later"}, "autoreset_mode must be one of"),
        ({"num_envs": 2, "max_episode_steps": 0}, "max_episode_steps must be a positive"),
    ],
)
def test_vector_entry_point_arguments(kwargs, match):
    with pytest.raises(UserError, match=match):
        gym.make_vec(ID, vectorization_mode="vector_entry_point", **kwargs)


# --- provenance: the potential says which file it is ----------------------------------------


def test_potential_keeps_its_source_and_the_hash_it_was_verified_against(tiny_checkpoint_dir):
    env = gym.make(ID, shaping="causal", checkpoint_dir=tiny_checkpoint_dir)
    pot = env.get_wrapper_attr("potential")
    weights = tiny_checkpoint_dir / ID / "causal.safetensors"
    assert pot.source == weights
    assert pot.sha256 == sha256_file(weights) == pot.metadata.weights_sha256
    assert pot.metadata.env_id == ID and pot.metadata.method == "causal"


def test_shaping_info_reports_what_make_loaded_not_a_new_lookup(tiny_checkpoint_dir, tmp_path):
    from confounded_envs.benchmark.config import RunConfig
    from confounded_envs.benchmark.envs import make_train_env, shaping_info

    cfg = RunConfig(ID, "causal", 0, checkpoint_dir=str(tiny_checkpoint_dir))
    env = make_train_env(cfg)
    loaded = tiny_checkpoint_dir / ID / "causal.safetensors"
    # Another potential appears where a second lookup would now look first.
    other = tmp_path / "other"
    write_random_checkpoint(other / ID / "causal", seed=9)
    cfg.checkpoint_dir = str(other)
    info = shaping_info(env)
    assert info["potential_path"] == str(loaded)
    assert info["potential_sha256"] == sha256_file(loaded)
    assert info["shaped"] and info["beta"] == 0.1 and info["gamma_pbrs"] == 1.0


# --- find_checkpoint: named sources must have it; else the first found wins ----------------


def test_named_source_wins_and_must_have_the_potential(tiny_checkpoint_dir, tmp_path, monkeypatch):
    env_dir = tmp_path / "env"
    write_random_checkpoint(env_dir / ID / "causal", seed=3)
    monkeypatch.setenv(CHECKPOINTS_ENV_VAR, str(env_dir))
    assert find_checkpoint(ID, "causal").path.is_relative_to(env_dir)
    named = find_checkpoint(ID, "causal", checkpoint_dir=tiny_checkpoint_dir)
    assert named.path.is_relative_to(tiny_checkpoint_dir)
    with pytest.raises(CheckpointNotFoundError, match=r"in dir .*typo \(which does not exist\)"):
        find_checkpoint(ID, "causal", checkpoint_dir=tmp_path / "typo")


def test_save_refuses_metadata_that_load_would_refuse(tmp_path):
    from dataclasses import replace

    from confounded_envs.checkpoints import save_checkpoint

    ckpt = load_checkpoint(write_random_checkpoint(tmp_path / "c"))
    bad = replace(ckpt.metadata, obs_std=[0.0] * 10)
    with pytest.raises(CheckpointError, match="obs_std must be finite and > 0"):
        save_checkpoint(tmp_path / "bad", ckpt.tensors, bad)
    assert not (tmp_path / "bad.safetensors").exists()


@pytest.mark.parametrize("where", ["checkpoint_dir", "nothing registered"])
def test_missing_potential_is_one_line_with_the_fit_command(tmp_path, where):
    """The fix (the fit command) is in the message, on the same line as the problem."""
    if where == "checkpoint_dir":
        kwargs = {"checkpoint_dir": tmp_path}
        env_id = ID
    else:
        env_id = confounded_envs.register_confounded("Hopper-v5", mask=[4])  # none packaged
        kwargs = {}
    try:
        with pytest.raises(CheckpointNotFoundError) as e:
            gym.make(env_id, shaping="causal", **kwargs)
    finally:
        if env_id != ID:  # gym.registry is global: later tests expect mask4 unregistered
            gym.registry.pop(env_id, None)
    assert "\n" not in str(e.value) and "python -m potentials.fit --env " + env_id in str(e.value)


@pytest.mark.parametrize("env_id", ["ConfoundedHopper-v5-mask_", "ConfoundedHopper-v5-mask1_"])
def test_an_id_with_a_malformed_mask_suffix_is_not_a_confounded_id(env_id, tmp_path):
    """``parse_confounded_id`` answers None for it (its contract), so the benchmark
    says "unknown env" instead of a ValueError traceback from the suffix parser."""
    from confounded_envs.benchmark import RunConfig, plan_jobs
    from confounded_envs.ids import parse_confounded_id

    assert parse_confounded_id(env_id) is None
    with pytest.raises(UserError, match=f"unknown env '{env_id}'"):
        plan_jobs([env_id], ["none"], [0], RunConfig("", "none", 0, out=tmp_path))


def test_register_confounded_refuses_a_zero_step_limit():
    """0 used to fall back to the task's limit without a word."""
    with pytest.raises(UserError, match="max_episode_steps must be a positive integer or None"):
        confounded_envs.register_confounded("Hopper-v5", mask=[2], max_episode_steps=0)
