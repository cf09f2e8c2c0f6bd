"""Shared fixtures: a temporary Minari directory and tiny Hopper datasets in it."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """Every test runs with one torch thread, and a test that changes it cannot leak.

    Why: two threads on a busy 2-core machine ran 7-10x slower than one (SAC: 74 -> 0.8
    steps/s), and torch.set_num_threads is process-wide, so one test's setting used to
    slow every test after it.
    """
    try:
        import torch
    except ImportError:  # the env-only install: nothing to pin
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(autouse=True)
def _no_user_registry(tmp_path_factory, monkeypatch):
    """Tests never see the developer's own ~/.config/confounded-envs/registry.yaml."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path_factory.mktemp("xdg")))
    # ... nor write resumable work dirs into the developer's ~/.cache
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path_factory.mktemp("xdg-cache")))
    # ... nor leave SB3's default log folders (/tmp/SB3-<time>) behind
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path_factory.mktemp("sb3-log")))
    monkeypatch.delenv("CONFOUNDED_ENVS_REGISTRY", raising=False)
    monkeypatch.delenv("CONFOUNDED_ENVS_CHECKPOINTS", raising=False)


@pytest.fixture
def minari_tmp(tmp_path, monkeypatch):
    """Point MINARI_DATASETS_PATH at an empty temporary directory; returns the path."""
    path = tmp_path / "minari"
    path.mkdir()
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(path))
    return path


@pytest.fixture
def tiny_dataset(minari_tmp) -> str:
    """A tiny Hopper dataset (scripted random policies, 50-step episodes, ~600 steps) in
    ``minari_tmp``, with both terminated and truncated episodes; returns its ID."""
    from potentials.collect import collect_tiny

    (ds_id,) = collect_tiny(
        "Hopper-v5", ["tiny"], steps_per_level=600, max_episode_steps=50, ref_episodes=5
    )
    return ds_id


@pytest.fixture
def tiny_levels(minari_tmp) -> list[str]:
    """Two tiny Hopper datasets of clearly different returns (random < still); their IDs."""
    from potentials.collect import collect_tiny

    return collect_tiny(
        "Hopper-v5",
        ["tiny-random", "tiny-still"],
        steps_per_level=400,
        max_episode_steps=50,
        ref_episodes=5,
    )
