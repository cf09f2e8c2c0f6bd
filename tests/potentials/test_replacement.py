"""potentials.replacement: a refit replaces the registered checkpoint only if it is sound on
95% of its data's states and ranks them better away from falls, both judged on that data."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from confounded_envs.checkpoints import load_checkpoint
from confounded_envs.potential import MLPPotential
from confounded_envs.registry import load_registry
from confounded_envs.testing import write_random_checkpoint
from potentials.evaluation_data import minari_data, potential_values
from potentials.replacement import Judged, choose, decide, main

ENV = "ConfoundedHopper-v5-mask2"


def _j(share: float, rho: float) -> Judged:
    return Judged(share, rho, 100, "states")


@pytest.mark.parametrize(
    "registered, candidate, replace, why",
    [
        (_j(1.0, 0.1), _j(0.94, 0.9), False, "94.0% of states, under 95%"),
        (_j(1.0, 0.1), _j(0.95, 0.2), True, "Spearman away from falls 0.200 > 0.100"),
        (_j(1.0, 0.3), _j(0.99, 0.3), False, "0.300 is not above the incumbent's 0.300"),
        (_j(1.0, math.nan), _j(0.99, -0.5), True, "-0.500 > nan"),  # undefined loses
        (None, _j(0.96, math.nan), True, "no incumbent to beat"),
    ],
)
def test_the_rule(registered, candidate, replace, why):
    got, text = decide(registered, candidate)
    assert got is replace and why in text


def test_a_conservative_value_is_judged_by_its_ranking_alone():
    got, why = decide(_j(0.5, 0.1), _j(0.2, 0.3), method="cql")
    assert got is True and "not an upper bound (20.0% >= RTG)" in why and "0.300 > 0.100" in why
    got, why = decide(_j(0.5, 0.3), _j(1.0, 0.2), method="cql")
    assert got is False and "not above the incumbent's 0.300" in why
    assert decide(_j(1.0, 0.1), _j(0.2, 0.3), method="causal")[0] is False  # a bound must be


def test_a_potential_that_is_not_a_value_is_not_judged():
    got, why = decide(_j(0.1, 0.1), _j(1.0, 0.9), method="trex")
    assert got is False and "not judged" in why and "learned reward" in why


def test_both_are_judged_on_the_refits_data_each_in_its_own_units(tiny_dataset, tmp_path):
    old = write_random_checkpoint(tmp_path / "pkg" / ENV / "causal", seed=0, datasets=["x/y-v0"])
    meta_path = old.with_suffix(".json")  # other reward units than the refit's (0, 1)
    meta = json.loads(meta_path.read_text())
    meta["reward_normalisation"] = {"mean": 0.5, "std": 2.0}
    meta_path.write_text(json.dumps(meta))
    reg = tmp_path / "registry.yaml"
    reg.write_text(f"checkpoints: {{{ENV}: {{causal: {{path: {old}}}}}}}\n")
    new = write_random_checkpoint(
        tmp_path / "refits" / ENV / "causal", seed=1, datasets=[tiny_dataset]
    )
    (c,) = choose(tmp_path / "refits", load_registry(reg).checkpoints, "minari", 10_000)
    assert (c.env_id, c.method, c.refit) == (ENV, "causal", new)
    assert c.incumbent is not None and c.incumbent.n_states == c.candidate.n_states > 0
    assert c.candidate.data == c.incumbent.data == f"minari: {tiny_dataset}"
    assert (c.replace, c.why) == decide(c.incumbent, c.candidate, "causal")
    # The refit's share, worked out here from its own data and units.
    ckpt = load_checkpoint(new)
    data = minari_data(ckpt.metadata)
    share = np.mean(potential_values(MLPPotential(ckpt), data.obs) >= data.rtg)
    assert c.candidate.sound_share == pytest.approx(share)
    # The registered one on the same states, against the return-to-go in its own units.
    was = load_checkpoint(old)
    theirs = minari_data(dataclasses.replace(was.metadata, datasets=[tiny_dataset]))
    assert not np.allclose(theirs.rtg, data.rtg)
    share = np.mean(potential_values(MLPPotential(was), theirs.obs) >= theirs.rtg)
    assert c.incumbent.sound_share == pytest.approx(share)


def test_the_cli_prints_and_writes_the_table(tiny_dataset, tmp_path, capsys):
    write_random_checkpoint(tmp_path / "refits" / ENV / "causal", datasets=[tiny_dataset])
    reg = tmp_path / "registry.yaml"
    reg.write_text("checkpoints: {}\n")
    out = tmp_path / "choice.md"
    argv = [str(tmp_path / "refits"), "--registry", str(reg), "--data", "minari"]
    assert main([*argv, "--out", str(out)]) == 0
    row = next(ln for ln in out.read_text().splitlines() if ln.startswith(f"| {ENV} |"))
    assert "| none | n/a |" in row  # nothing registered for it in this registry
    assert row in capsys.readouterr().out
    # --against: the incumbents are another directory's refits (box against paper).
    write_random_checkpoint(tmp_path / "paper" / ENV / "causal", seed=3, datasets=[tiny_dataset])
    assert (
        main([str(tmp_path / "refits"), "--against", str(tmp_path / "paper"), "--data", "minari"])
        == 0
    )
    row = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith(f"| {ENV} |"))
    assert "| none | n/a |" not in row


def test_the_table_shows_the_rule_word_for_word_beside_the_cql_exemption(tmp_path):
    from potentials.replacement import Choice, table

    old, new = _j(0.5, 0.1), _j(0.2, 0.3)  # a CQL refit: below the RTG, ranks better
    replace, why = decide(old, new, "cql")
    cql = Choice(ENV, "cql", tmp_path, old, new, replace, why, decide(old, new, "causal")[0])
    trex = Choice(ENV, "trex", tmp_path, old, new, *decide(old, new, "trex"), None)
    rows = [ln for ln in table([cql, trex]).splitlines() if ln.startswith(f"| {ENV} |")]
    assert rows[0].startswith(f"| {ENV} | cql |") and "| **yes** |" in rows[0]
    assert rows[0].endswith("| no |")  # the 95% clause for every value would keep the old
    assert rows[1].endswith("| n/a |")


def test_bad_input_is_one_line(minari_tmp, tmp_path, capsys):
    assert main([str(tmp_path)]) == 2
    assert "no refits under" in capsys.readouterr().err
    write_random_checkpoint(
        tmp_path / ENV / "causal", datasets=["confounded/hopper/simple-v7"]
    )  # neither local nor sampled
    assert main([str(tmp_path), "--data", "sample"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no data of its datasets" in err[0]
