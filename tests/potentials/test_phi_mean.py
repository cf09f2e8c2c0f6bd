"""``potentials.phi_mean``: a causal checkpoint's mean potential, recorded in its JSON."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from confounded_envs.checkpoints import load_checkpoint, sha256_file
from confounded_envs.masks import Mask
from confounded_envs.potential import MLPPotential
from confounded_envs.registry import add_checkpoint_entry, find_checkpoint
from confounded_envs.testing import write_random_checkpoint
from potentials.phi_mean import ROOT, add_phi_mean, main

ID = "ConfoundedHopper-v5-mask2"


def test_phi_mean_is_the_mean_potential_on_the_tasks_committed_sample(tmp_path):
    weights = write_random_checkpoint(tmp_path / ID / "causal")
    before = weights.read_bytes()
    meta = add_phi_mean(weights)
    obs = np.load(ROOT / "tests" / "data" / "hopper_sample.npz")["obs"]
    masked = Mask.create([2], obs_dim=11).split(obs)[0]
    expected = float(MLPPotential(load_checkpoint(weights))(masked).astype(np.float64).mean())
    assert meta.phi_mean == pytest.approx(expected, rel=1e-12)
    assert meta.phi_mean_data == "tests/data/hopper_sample.npz"
    assert load_checkpoint(weights).metadata.phi_mean == meta.phi_mean  # written
    assert weights.read_bytes() == before  # the weights are untouched


def test_cli_updates_the_registry_entry(tmp_path, capsys):
    weights = write_random_checkpoint(tmp_path / ID / "causal")
    reg = tmp_path / "reg.yaml"
    add_checkpoint_entry(reg, ID, "causal", weights)
    assert main([str(weights), "--register", str(reg)]) == 0
    assert "phi_mean" in capsys.readouterr().out
    entry = yaml.safe_load(reg.read_text())["checkpoints"][ID]["causal"]
    assert entry["metadata_sha256"] == sha256_file(weights.with_suffix(".json"))
    found = find_checkpoint(ID, "causal", registry=reg)
    assert found is not None
    obs = np.load(ROOT / "tests" / "data" / "hopper_sample.npz")["obs"]
    masked = Mask.create([2], obs_dim=11).split(obs)[0]
    expected = float(MLPPotential(load_checkpoint(weights))(masked).astype(np.float64).mean())
    loaded = load_checkpoint(found.path, metadata_sha256=found.metadata_sha256)
    assert loaded.metadata.phi_mean == pytest.approx(expected, rel=1e-12)


def test_cli_on_a_missing_checkpoint_is_one_line(tmp_path, capsys):
    assert main([str(tmp_path / "nothing.safetensors")]) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and len(err.strip().splitlines()) == 1
