"""Fixtures for the env-suite tests: tiny random checkpoints, written in the test."""

from __future__ import annotations

from pathlib import Path

import pytest

from confounded_envs.testing import write_random_checkpoint


@pytest.fixture
def tiny_checkpoint_dir(tmp_path: Path) -> Path:
    """``DIR/<env_id>/<method>`` layout, as ``potentials.fit --out DIR`` writes it."""
    env = "ConfoundedHopper-v5-mask2"
    for method in ("causal", "trex"):
        write_random_checkpoint(tmp_path / env / method, method=method)
    write_random_checkpoint(tmp_path / env / "cql", method="cql", actor_dim=3)
    return tmp_path


@pytest.fixture
def one_torch_thread():
    """One torch thread in the test (as the benchmark's processes run), then the caller's."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def stop_sb3_before_snapshot(monkeypatch):
    """``stop(step)``: the SB3 engine stops (KeyboardInterrupt) just before its snapshot
    at ``step``, after logging that step's rows, as a killed job would; ``stop`` returns
    the callable that undoes it."""
    from confounded_envs.benchmark.engines import sb3

    real_save = sb3.save_snapshot

    def stop(step: int):
        def save(model, directory, state):
            if state["timesteps"] == step:
                raise KeyboardInterrupt
            real_save(model, directory, state)

        monkeypatch.setattr(sb3, "save_snapshot", save)
        return lambda: monkeypatch.setattr(sb3, "save_snapshot", real_save)

    return stop
