"""Model cards: YAML front matter that matches the checkpoint, one card per checkpoint."""

from __future__ import annotations

import json

import pytest
import yaml

from confounded_envs.checkpoints import checkpoint_paths
from confounded_envs.registry import package_registry
from potentials.checkpoint_report import main, measure
from potentials.model_cards import NOT_RECORDED, write_card

ID = "ConfoundedHopper-v5-mask2"


def _front(path) -> dict:
    text = path.read_text()
    assert text.startswith("---\n")
    return yaml.safe_load(text.split("---\n")[1])


def test_a_causal_card_carries_the_metadata_hashes_and_informativeness(tmp_path):
    reg = package_registry()
    entry = reg.checkpoints[(ID, "causal")]
    meta = json.loads(checkpoint_paths(entry.path)[1].read_text())
    m = measure(reg, ID, "causal", "sample")
    card = write_card(tmp_path, meta, entry, m)
    assert card == tmp_path / ID / "causal.md"
    front = _front(card)
    assert (front["env_id"], front["method"], front["hidden_dims"]) == (ID, "causal", [2])
    assert front["datasets"] == meta["datasets"]
    assert front["hyperparameters"] == meta["hyperparameters"]
    assert front["weights_sha256"] == entry.sha256
    assert front["metadata_sha256"] == entry.metadata_sha256
    assert front["license"] == "MIT"
    assert front["library_versions"] == NOT_RECORDED  # packaged before versions were kept
    assert front["fit_cost"] == NOT_RECORDED  # and before costs were
    info = front["informativeness"]
    assert info["verdict"] == m.verdict and info["tightness"] == pytest.approx(
        m.stats.tightness, abs=1e-4
    )
    body = card.read_text()
    assert f'gym.make("{ID}", shaping="causal")' in body and "**" + m.verdict + "**" in body


def test_cli_writes_a_card_per_checkpoint_without_data(tmp_path, capsys):
    assert main(["--data", "none", "--cards", str(tmp_path / "cards")]) == 0
    cards = sorted((tmp_path / "cards").glob("*/*.md"))
    assert len(cards) == len(package_registry().checkpoints)
    front = _front(tmp_path / "cards" / ID / "trex.md")
    assert front["method"] == "trex" and front["informativeness"] == "no data"
    assert "model cards under" in capsys.readouterr().out


def test_a_new_fits_card_gives_its_cost_in_hours(tmp_path):
    reg = package_registry()
    entry = reg.checkpoints[(ID, "trex")]
    meta = json.loads(checkpoint_paths(entry.path)[1].read_text())
    cpu = "Some CPU (x86_64, 2 CPUs)"
    meta["metrics"]["cost"] = {"cpu_s": 5400.0, "wall_s": 7200.0, "cpu_hours": 1.5,
                               "torch_threads": 1, "machine": cpu}  # fmt: skip
    front = _front(write_card(tmp_path, meta, entry, None))
    assert front["fit_cost"] == {
        "cpu_hours": 1.5, "wall_hours": 2.0, "torch_threads": 1,
        "machine": cpu,
    }  # fmt: skip
