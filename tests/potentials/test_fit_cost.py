"""What a fit cost: wall and CPU seconds per phase, summed over resumes, apart from the history."""

from __future__ import annotations

import json

import pytest
import torch
from torch import nn

from potentials.training import COST_FILE, Phase, Trainer, fit_cost


def _phase(epochs: int, calls: list[int], kill_at: int | None = None) -> Phase:
    torch.manual_seed(0)  # the same net in every trainer, so the histories can be compared
    net = nn.Linear(4, 1)
    opt = torch.optim.SGD(net.parameters(), lr=0.1)
    x = torch.ones(64, 4)

    def epoch(ep: int) -> dict[str, float]:
        if ep == kill_at:
            raise KeyboardInterrupt
        calls.append(ep)
        opt.zero_grad()
        loss = net(x).pow(2).mean()
        loss.backward()
        opt.step()
        return {"loss": loss.item()}

    return Phase("toy", epochs, {"net": net}, {"net": opt}, epoch)


def test_cost_counts_every_epoch_once_across_a_resume_and_leaves_the_history_alone(tmp_path):
    whole = Trainer(tmp_path / "whole", {"a": 1}, seed=0, progress=False)
    history = whole.run(_phase(4, []))
    cost = fit_cost(tmp_path / "whole")
    assert cost is not None and cost["phases"]["toy"]["epochs"] == 4
    assert cost["cpu_s"] > 0 and cost["wall_s"] > 0
    assert cost["cpu_hours"] == pytest.approx(cost["cpu_s"] / 3600)
    assert all(set(row) == {"epoch", "loss"} for row in history)  # no timings in the history

    run_dir = tmp_path / "killed"
    with pytest.raises(KeyboardInterrupt):
        Trainer(run_dir, {"a": 1}, seed=0, progress=False).run(_phase(4, [], kill_at=2))
    before = fit_cost(run_dir)
    assert before is not None and before["phases"]["toy"]["epochs"] == 2
    calls: list[int] = []
    resumed = Trainer(run_dir, {"a": 1}, seed=0, progress=False).run(_phase(4, calls))
    after = fit_cost(run_dir)
    assert calls == [2, 3] and after is not None and after["phases"]["toy"]["epochs"] == 4
    assert after["wall_s"] > before["wall_s"] and after["cpu_s"] >= before["cpu_s"]
    assert resumed == history  # a resumed fit's history equals an uninterrupted one's


def test_a_snapshot_from_before_costs_were_kept_gives_unknown_not_zero(tmp_path):
    run_dir = tmp_path / "old"
    with pytest.raises(KeyboardInterrupt):
        Trainer(run_dir, {"a": 1}, seed=0, progress=False).run(_phase(3, [], kill_at=1))
    snap = run_dir / "toy.pt"
    state = torch.load(snap, weights_only=True)
    del state["cost"]  # as written before this field existed
    torch.save(state, snap)
    (run_dir / COST_FILE).unlink()
    Trainer(run_dir, {"a": 1}, seed=0, progress=False).run(_phase(3, []))
    cost = fit_cost(run_dir)
    assert cost is not None and cost["phases"]["toy"]["epochs"] == 3
    assert cost["cpu_s"] is None and cost["cpu_hours"] is None and cost["wall_s"] is None
    json.loads((run_dir / COST_FILE).read_text())  # strict JSON: null, never NaN


def test_no_cost_file_means_no_cost(tmp_path):
    assert fit_cost(tmp_path) is None
