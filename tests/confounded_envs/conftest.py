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
