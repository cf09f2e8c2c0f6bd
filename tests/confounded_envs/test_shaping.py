"""PBRS: telescoping, truncation, defaults, vector == single, checkpoint loading and errors."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import yaml
from gymnasium.vector import AutoresetMode

import confounded_envs  # noqa: F401
from confounded_envs import CheckpointError, PotentialShapedReward, VectorPotentialShapedReward
from confounded_envs.checkpoints import load_checkpoint
from confounded_envs.potential import MLPPotential
from confounded_envs.registry import CHECKPOINTS_ENV_VAR, REGISTRY_ENV_VAR, add_checkpoint_entry
from confounded_envs.testing import write_random_checkpoint as write_tiny_checkpoint

ID = "ConfoundedHopper-v5-mask2"


def phi_height(obs):
    return float(obs[0] * 10.0)  # torso height: a potential with a known value


def _episode(env, seed, max_steps=2000):
    env.action_space.seed(seed)
    _, info = env.reset(seed=seed)
    phi0, steps = info["potential"], []
    for _ in range(max_steps):
        _, r, term, trunc, info = env.step(env.action_space.sample())
        steps.append((r, info, term, trunc))
        if term or trunc:
            break
    return phi0, steps


def test_shaping_telescopes_on_terminated_episode():
    env = gym.make(ID, shaping=phi_height, beta=0.3)
    phi0, steps = _episode(env, seed=0)
    assert steps[-1][2], "random Hopper episodes terminate (falls) well before 1000 steps"
    total = sum(i["shaping_reward"] for _, i, _, _ in steps)
    np.testing.assert_allclose(total, -0.3 * phi0, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(phi0, 10 * env.reset(seed=0)[0][0])
    for r, info, *_ in steps:
        np.testing.assert_allclose(r, info["original_reward"] + info["shaping_reward"])


def test_original_reward_is_the_unwrapped_tasks_reward():
    # r = original + shaping is true of any split; this ties "original" to Hopper itself.
    env, plain = gym.make(ID, shaping=phi_height, beta=0.3), gym.make("Hopper-v5")
    env.reset(seed=3)
    plain.reset(seed=3)
    rng = np.random.default_rng(3)
    for _ in range(200):
        a = rng.uniform(-1, 1, 3)
        _, r, term, trunc, info = env.step(a)
        _, r_plain, term_plain, trunc_plain, _ = plain.step(a)
        assert info["original_reward"] == r_plain and (term, trunc) == (term_plain, trunc_plain)
        assert r != r_plain  # the shaped reward reaches the agent
        if term or trunc:
            break
    assert term, "a random Hopper falls within 200 steps"


def test_truncation_keeps_the_real_potential():
    env = gym.make(ID, shaping=phi_height, beta=1.0, max_episode_steps=5)
    phi0, steps = _episode(env, seed=1)
    _, info, term, trunc = steps[-1]
    assert trunc and not term and len(steps) == 5
    assert info["potential"] != 0.0
    total = sum(i["shaping_reward"] for _, i, _, _ in steps)
    np.testing.assert_allclose(total, info["potential"] - phi0, rtol=1e-12)


def test_gamma_pbrs_and_info_fields():
    env = gym.make(ID, shaping=phi_height, beta=2.0, gamma_pbrs=0.9)
    obs0, info0 = env.reset(seed=0)
    obs1, r, term, _, info = env.step(env.action_space.sample())
    assert not term
    # phi from the observations the agent got (dim 0, torso height, is not masked), not
    # from the wrapper's own info.
    assert info0["potential"] == pytest.approx(10 * obs0[0], rel=1e-12)
    assert info["potential"] == pytest.approx(10 * obs1[0], rel=1e-12)
    np.testing.assert_allclose(info["shaping_reward"], 2.0 * (0.9 * 10 * obs1[0] - 10 * obs0[0]))
    np.testing.assert_allclose(r, info["original_reward"] + info["shaping_reward"])
    assert set(info) >= {"original_reward", "shaping_reward", "potential", "hidden_obs"}


def test_default_beta_comes_from_registry(tiny_checkpoint_dir):
    table = {"causal": 0.1, "cql": 0.1, "trex": 1.0}  # the paper's Hopper row
    for method, beta in table.items():
        env = gym.make(ID, shaping=method, checkpoint_dir=tiny_checkpoint_dir)
        assert env.get_wrapper_attr("beta") == beta
    env = gym.make(ID, shaping="causal", checkpoint_dir=tiny_checkpoint_dir, beta=0.5)
    assert env.get_wrapper_attr("beta") == 0.5
    cheetah = yaml.safe_load(open(confounded_envs.registry.PACKAGE_DIR / "registry.yaml"))
    assert cheetah["tasks"]["HalfCheetah-v5"]["beta"] == {
        "causal": 0.001,
        "cql": 0.001,
        "trex": 1.0,
    }
    assert cheetah["tasks"]["Walker2d-v5"]["beta"]["cql"] == 0.01


def test_numpy_potential_matches_torch_forward(tmp_path):
    torch = pytest.importorskip("torch")
    w = write_tiny_checkpoint(tmp_path / "c", heads=2)
    ckpt = load_checkpoint(w)
    obs = np.random.default_rng(0).normal(size=(64, 10))
    t = {k: torch.from_numpy(v).double() for k, v in ckpt.tensors.items()}
    m = ckpt.metadata
    x = (torch.from_numpy(obs) - torch.tensor(m.obs_mean).double()) / torch.tensor(
        m.obs_std
    ).double()
    outs = []
    for head in ("v0", "v1"):
        h = x
        for i in range(3):
            h = h @ t[f"{head}.{i}.weight"].T + t[f"{head}.{i}.bias"]
            h = torch.relu(h) if i < 2 else h
        outs.append(h[:, 0])
    expected = torch.minimum(*outs).numpy()
    np.testing.assert_allclose(MLPPotential(ckpt)(obs), expected, rtol=1e-4, atol=1e-5)
    # a single row gives what the batch gives
    np.testing.assert_allclose(MLPPotential(ckpt)(obs[:1]), expected[:1], rtol=1e-4, atol=1e-5)


def test_single_row_kernel_and_numpy_fallback_agree(tmp_path, monkeypatch):
    from confounded_envs import _kernels

    ckpt = load_checkpoint(write_tiny_checkpoint(tmp_path / "c", heads=2))
    obs = np.random.default_rng(3).normal(size=(16, 10))
    compiled = [MLPPotential(ckpt).row(o) for o in obs]
    monkeypatch.setattr(_kernels, "heads_row", None)
    fallback = [MLPPotential(ckpt).row(o) for o in obs]
    np.testing.assert_allclose(compiled, fallback, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(compiled, MLPPotential(ckpt)(obs), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("reduce", ["min", "mean"])
def test_batch_kernel_matches_numpy_path_and_keeps_nans(tmp_path, monkeypatch, reduce):
    from confounded_envs import _kernels

    if _kernels.heads_batch is None:
        pytest.skip("numba or scipy missing: the numpy path is the only batch path")
    w = write_tiny_checkpoint(tmp_path / "c", heads=2, hidden=(16, 16, 16))
    ckpt = load_checkpoint(w)
    ckpt.metadata.network["reduce"] = reduce
    obs = np.random.default_rng(5).normal(size=(9, 10))
    obs[4, 2] = np.nan
    heads = MLPPotential(ckpt).heads
    compiled, reference = heads.batch(obs), heads.numpy_batch(obs)
    assert np.isnan(compiled[4]) and np.isnan(reference[4])
    ok = ~np.isnan(reference)
    np.testing.assert_allclose(compiled[ok], reference[ok], rtol=1e-5, atol=1e-6)
    monkeypatch.setattr(_kernels, "heads_batch", None)
    # Without the kernel, batch() is the numpy path itself. Compare on the same rows:
    # BLAS may block 8 and 9 rows differently and move the last bit.
    np.testing.assert_array_equal(heads.batch(obs[ok]), heads.numpy_batch(obs[ok]))


def test_actor_critic_potential_is_deterministic(tmp_path):
    w = write_tiny_checkpoint(tmp_path / "q", actor_dim=3, method="cql")
    pot = MLPPotential(load_checkpoint(w))
    obs = np.random.default_rng(1).normal(size=(4, 10))
    v = pot(obs)
    assert v.shape == (4,) and np.isfinite(v).all()
    np.testing.assert_array_equal(v, pot(obs))


def _same_infos(iv, is_, done, mode):
    """The twin's info arrays against SyncVectorEnv over single-env wrappers. The twin
    reports every row on every step (as Gymnasium's vector RecordEpisodeStatistics does);
    the sync env leaves out a NEXT_STEP reset row (whose reward is 0) and moves a
    SAME_STEP finished row's step info into ``final_info``."""
    for key in ("shaping_reward", "original_reward"):
        assert iv[f"_{key}"].all()
        here = is_[f"_{key}"]
        np.testing.assert_allclose(iv[key][here], is_[key][here], rtol=1e-6, atol=1e-6)
        if mode == AutoresetMode.NEXT_STEP:
            np.testing.assert_array_equal(iv[key][~here], 0.0)
        else:
            assert np.array_equal(~here, done)
            if done.any():
                final = is_["final_info"]
                np.testing.assert_allclose(iv[key][done], final[key][done], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(iv["potential"], is_["potential"], rtol=1e-6, atol=1e-6)


def _vec_vs_single(shaping, mode, steps=300, n=3, **kw):
    vec = gym.make_vec(
        ID,
        num_envs=n,
        vectorization_mode="vector_entry_point",
        shaping=shaping,
        max_episode_steps=40,
        autoreset_mode=mode,
        **kw,
    )
    assert isinstance(vec, VectorPotentialShapedReward)
    assert vec.autoreset_mode == mode
    singles = gym.vector.SyncVectorEnv(
        [lambda: gym.make(ID, shaping=shaping, max_episode_steps=40, **kw) for _ in range(n)],
        autoreset_mode=mode,
    )
    seeds = list(range(n))
    vec.reset(seed=seeds)
    singles.reset(seed=seeds)
    rng = np.random.default_rng(0)
    falls = cuts = 0
    for _ in range(steps):
        a = rng.uniform(-1, 1, size=(n, 3))
        ov, rv, tv, trv, iv = vec.step(a)
        os_, rs, ts, trs, is_ = singles.step(a)
        np.testing.assert_array_equal(ov, os_)
        np.testing.assert_allclose(rv, rs, rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(tv, ts)
        np.testing.assert_array_equal(trv, trs)
        _same_infos(iv, is_, ts | trs, mode)
        falls += int(tv.sum())
        cuts += int((trv & ~tv).sum())
    assert falls > 0 and cuts > 0  # both kinds of episode end were crossed


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_rewards_match_single_env(tiny_checkpoint_dir, mode):
    _vec_vs_single("causal", mode, checkpoint_dir=tiny_checkpoint_dir)
    _vec_vs_single(phi_height, mode, beta=0.5)


def test_vector_wrapper_on_users_vector_env():
    envs = VectorPotentialShapedReward(
        gym.make_vec(ID, num_envs=2, vectorization_mode="sync"), phi_height, beta=0.1
    )
    _, info = envs.reset(seed=0)
    _, r, *_, info = envs.step(envs.action_space.sample())
    np.testing.assert_allclose(r, info["original_reward"] + info["shaping_reward"])


def test_unknown_shaping_lists_valid_names():
    with pytest.raises(ValueError, match=r"unknown shaping 'causl'.*'causal', 'cql', 'trex'"):
        gym.make(ID, shaping="causl")


def test_missing_checkpoint_names_fit_command(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    monkeypatch.delenv(REGISTRY_ENV_VAR, raising=False)
    monkeypatch.delenv(CHECKPOINTS_ENV_VAR, raising=False)
    with pytest.raises(ValueError) as e:
        gym.make("ConfoundedAdroitHandDoor-v1-mask1", shaping="causal")
    msg = str(e.value)
    assert "python -m potentials.fit --env ConfoundedAdroitHandDoor-v1-mask1 --method causal" in msg
    assert "--dataset D4RL/door/human-v2" in msg


def test_checkpoint_hash_mismatch_is_refused(tiny_checkpoint_dir, tmp_path):
    w = tiny_checkpoint_dir / ID / "causal.safetensors"
    reg = tmp_path / "reg.yaml"
    add_checkpoint_entry(reg, ID, "causal", w)
    assert gym.make(ID, shaping="causal", registry=reg) is not None
    data = yaml.safe_load(reg.read_text())
    data["checkpoints"][ID]["causal"]["sha256"] = "0" * 64
    reg.write_text(yaml.safe_dump(data))
    with pytest.raises(CheckpointError, match="sha256 .* registry expects 0000"):
        gym.make(ID, shaping="causal", registry=reg)


def test_tampered_weights_fail_the_metadata_hash(tiny_checkpoint_dir):
    w = tiny_checkpoint_dir / ID / "trex.safetensors"
    blob = bytearray(w.read_bytes())
    blob[-1] ^= 0xFF
    w.write_bytes(bytes(blob))
    with pytest.raises(CheckpointError, match="weights_sha256"):
        gym.make(ID, shaping="trex", checkpoint_dir=tiny_checkpoint_dir)


def test_obs_size_mismatch_is_refused(tmp_path):
    w = write_tiny_checkpoint(tmp_path / "x", env_id="ConfoundedHopper-v5-mask5_6", obs_dim=9)
    with pytest.raises(CheckpointError, match="expects 9-dim observations but the env gives 10"):
        gym.make(ID, shaping=str(w))
    other = write_tiny_checkpoint(tmp_path / "y", env_id="ConfoundedHopper-v5-mask1", obs_dim=10)
    with pytest.raises(CheckpointError, match="made for ConfoundedHopper-v5-mask1"):
        gym.make(ID, shaping=str(other))


def test_missing_checkpoint_file(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        gym.make(ID, shaping=str(tmp_path / "nope.safetensors"))


def test_env_variables_point_at_user_checkpoints(tiny_checkpoint_dir, tmp_path, monkeypatch):
    monkeypatch.setenv(CHECKPOINTS_ENV_VAR, str(tiny_checkpoint_dir))
    env = gym.make(ID, shaping="causal")
    _, info = env.reset(seed=0)
    assert np.isfinite(info["potential"])
    # The package ships a causal and a trex potential for this ID too: only the path
    # shows which one was loaded.
    source = env.get_wrapper_attr("potential").source
    assert source == tiny_checkpoint_dir / ID / "causal.safetensors"
    monkeypatch.delenv(CHECKPOINTS_ENV_VAR)
    reg = tmp_path / "user.yaml"
    add_checkpoint_entry(reg, ID, "trex", tiny_checkpoint_dir / ID / "trex.safetensors")
    monkeypatch.setenv(REGISTRY_ENV_VAR, str(reg))
    trex = gym.make(ID, shaping="trex")
    trex_file = tiny_checkpoint_dir / ID / "trex.safetensors"
    assert trex.get_wrapper_attr("potential").source == trex_file
    assert trex.get_wrapper_attr("beta") == 1.0


def test_checkpoint_metadata_is_json_with_all_fields(tiny_checkpoint_dir):
    meta = json.loads((tiny_checkpoint_dir / ID / "causal.json").read_text())
    for key in (
        "method",
        "env_id",
        "base_id",
        "mask",
        "obs_dim",
        "obs_mean",
        "obs_std",
        "reward_normalisation",
        "gamma",
        "datasets",
        "hyperparameters",
        "package_version",
        "created",
        "weights_sha256",
    ):
        assert key in meta


def test_saved_weights_get_the_same_mode_as_any_new_file(tmp_path):
    # safetensors alone writes 0600, which an installed package's other users cannot read
    w = write_tiny_checkpoint(tmp_path / "c")
    assert w.stat().st_mode & 0o777 == w.with_suffix(".json").stat().st_mode & 0o777


def test_sb3_sac_learns_on_shaped_env(tiny_checkpoint_dir):
    from stable_baselines3 import SAC

    env = gym.make(ID, shaping="causal", checkpoint_dir=tiny_checkpoint_dir)
    model = SAC("MlpPolicy", env, learning_starts=32, batch_size=32, seed=0, device="cpu")
    model.learn(96)
    assert model.num_timesteps == 96


def test_sb3_replay_buffer_holds_the_shaped_reward():
    # SB3's warm-up actions come from its seed, so the shaped and the plain env visit the
    # same states; the buffers' rewards then differ by beta (phi(s') - phi(s)) alone,
    # phi(s') = 0 at a fall, phi = 10 x torso height of the stored observations.
    from stable_baselines3 import SAC

    buffers = []
    for env in (gym.make(ID, shaping=phi_height, beta=0.5), gym.make(ID)):
        model = SAC("MlpPolicy", env, learning_starts=40, batch_size=32, seed=0, device="cpu")
        model.learn(40)
        buffers.append(model.replay_buffer)
    shaped, plain = buffers
    n = 40
    np.testing.assert_array_equal(shaped.observations[:n], plain.observations[:n])
    obs, nxt = shaped.observations[:n, 0], shaped.next_observations[:n, 0]
    fell = shaped.dones[:n, 0].astype(bool) & ~shaped.timeouts[:n, 0].astype(bool)
    assert fell.any()
    phi_next = np.where(fell, 0.0, 10 * nxt[:, 0])
    np.testing.assert_allclose(
        shaped.rewards[:n, 0] - plain.rewards[:n, 0], 0.5 * (phi_next - 10 * obs[:, 0]), atol=1e-5
    )


def test_wrapper_direct_use():
    env = PotentialShapedReward(gym.make("Hopper-v5"), phi_height, beta=1.0)
    _, info = env.reset(seed=0)
    assert info["potential"] == pytest.approx(phi_height(env.unwrapped._get_obs()))


def test_partial_reset_keeps_other_rows(tiny_checkpoint_dir):
    """reset(options={"reset_mask": ...}) re-bases only the reset rows (DISABLED mode)."""
    envs = gym.make_vec(
        ID,
        num_envs=2,
        vectorization_mode="vector_entry_point",
        shaping=phi_height,
        beta=1.0,
        autoreset_mode=AutoresetMode.DISABLED,
    )
    envs.reset(seed=[0, 1])
    _, _, _, _, info = envs.step(envs.action_space.sample())
    before = envs._phi.copy()
    obs, info = envs.reset(options={"reset_mask": np.array([True, False])})
    assert envs._phi[0] == pytest.approx(phi_height(obs[0]))
    assert envs._phi[1] == before[1]  # row 1 was not reset: its phi(s) is kept


def test_mask_override_cannot_use_another_masks_potential(tiny_checkpoint_dir):
    with pytest.raises(FileNotFoundError, match="ConfoundedHopper-v5-mask3"):
        gym.make(ID, mask=[3], shaping="causal", checkpoint_dir=tiny_checkpoint_dir)


def test_named_source_without_the_entry_is_an_error(tiny_checkpoint_dir, tmp_path):
    with pytest.raises(FileNotFoundError, match="no 'causal' potential .* in dir"):
        gym.make(ID, shaping="causal", checkpoint_dir=tmp_path / "typo")
    reg = tmp_path / "reg.yaml"
    add_checkpoint_entry(reg, ID, "trex", tiny_checkpoint_dir / ID / "trex.safetensors")
    with pytest.raises(FileNotFoundError, match="in registry"):
        gym.make(ID, shaping="causal", registry=reg)


def test_nan_observation_gives_nan_potential_on_both_paths(tmp_path):
    pot = MLPPotential(load_checkpoint(write_tiny_checkpoint(tmp_path / "c")))
    obs = np.zeros((2, 10))
    obs[:, 3] = np.nan
    assert np.isnan(pot(obs)).all() and np.isnan(pot.row(obs[0]))


@pytest.mark.parametrize("shape", [(10,), (1, 9), (2, 3, 10)])
def test_a_packaged_potential_refuses_what_is_not_a_batch_in_one_line(shape):
    from confounded_envs.errors import UserError
    from confounded_envs.potential import MLPPotential
    from confounded_envs.registry import package_registry

    entry = package_registry().checkpoints[("ConfoundedHopper-v5-mask2", "causal")]
    potential = MLPPotential(load_checkpoint(entry.path))
    with pytest.raises(UserError, match=r"takes a batch of shape \(B, 10\).*row\(obs\)"):
        potential(np.zeros(shape))
    row = np.linspace(-1, 1, 10)
    assert potential(row[None])[0] == pytest.approx(potential.row(row), rel=1e-5)


def test_vector_wrapper_records_its_args_and_its_spec_round_trips():
    """As Gymnasium's vector wrappers: the constructor's scalars are recorded, and
    make_vec of the env's spec rebuilds an env that gives the same rewards."""
    import numpy as np

    from confounded_envs.wrappers.vector import VectorPotentialShapedReward

    envs = gym.make_vec("ConfoundedHopper-v5-mask2", 2, vectorization_mode="vector_entry_point",
                        shaping="constant")  # fmt: skip
    assert isinstance(envs, VectorPotentialShapedReward)
    assert isinstance(envs, gym.utils.RecordConstructorArgs)
    assert envs._saved_kwargs == {"beta": 0.1, "gamma": 1.0, "env_id": "ConfoundedHopper-v5-mask2"}
    again = gym.make_vec(envs.spec, 2)

    def rewards(e):
        e.reset(seed=0)
        e.action_space.seed(0)
        return np.array([e.step(e.action_space.sample())[1] for _ in range(5)])

    np.testing.assert_array_equal(rewards(envs), rewards(again))
