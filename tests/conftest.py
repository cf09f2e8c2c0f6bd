"""Shared fixtures: a temporary Minari directory and tiny Hopper datasets in it."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _no_user_registry(tmp_path_factory, monkeypatch):
    """Tests never see the developer's own ~/.config/confounded-envs/registry.yaml."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path_factory.mktemp("xdg")))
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
        "Hopper-v5", ["tiny-random", "tiny-still"], steps_per_level=400, max_episode_steps=50,
        ref_episodes=5,
    )
