"""benchmarks/fit_curves.py: the refits' curves, where each stopped, what each cost."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location(
    "fit_curves", Path(__file__).parents[1] / "benchmarks" / "fit_curves.py"
)
assert _spec and _spec.loader
curves = importlib.util.module_from_spec(_spec)
sys.modules["fit_curves"] = curves  # its dataclass looks its module up
_spec.loader.exec_module(curves)

ID = "ConfoundedHopper-v5-mask2"


def _fit(root, env, method, logs, config, scale=None, cost=None):
    run = root / env / f"{method}.run"
    run.mkdir(parents=True)
    for phase, rows in logs.items():
        keys = list(rows[0])
        lines = [",".join(keys)] + [",".join(str(r[k]) for k in keys) for r in rows]
        (run / f"{phase}.csv").write_text("\n".join(lines) + "\n")
    (run / "config.json").write_text(json.dumps(config))
    if scale is not None:
        norm = {"kind": "standardise", "mean": scale[0], "std": scale[1]}
        (run.with_suffix(".json")).write_text(json.dumps({"reward_normalisation": norm}))
    if cost is not None:
        (run / "cost.json").write_text(json.dumps(cost))
    return run


# mean_value 1, 2, 2.5, 2.51, 2.52: with scale (1, 2) and gamma 0.5 the bound is
# 2 v + 2: 4, 6, 7, 7.02, 7.04; over a window of 2 the last move is 0.04 / 7 = 0.57%.
VALUES = [1.0, 2.0, 2.5, 2.51, 2.52]
CONFIG = {"gamma": 0.5, "stop_tolerance": 0.01, "stop_window": 2, "value_epochs": 200}
COST = {"phase2_value": {"epochs": 5, "wall_s": 10.0, "cpu_s": 7200.0}}


def test_a_stopped_causal_fit_its_bound_in_reward_units_and_its_cost(tmp_path):
    rows = [{"epoch": i, "mean_value": v, "value_loss": 0.1} for i, v in enumerate(VALUES)]
    _fit(tmp_path, ID, "causal", {"phase2_value": rows}, CONFIG, (1.0, 2.0), COST)
    (fit,) = curves.read_fits(tmp_path)
    assert curves.bound_curve(fit) == pytest.approx([4.0, 6.0, 7.0, 7.02, 7.04])
    moved = curves.moves(curves.bound_curve(fit), 2)
    assert math.isnan(moved[1]) and moved[4] == pytest.approx(0.04 / 7.0)
    assert curves.stop_epoch(fit) == 5
    row = curves.table([fit]).splitlines()[2]
    assert row == f"| `{ID}` | causal | phase2_value 5 | at epoch 5 | 7.04 | 2.00 |"


def test_a_running_fit_is_in_normalised_units_and_a_full_one_did_not_stop(tmp_path):
    rows = [{"epoch": i, "mean_value": v} for i, v in enumerate(VALUES)]
    _fit(tmp_path / "a", ID, "causal", {"phase2_value": rows}, CONFIG)  # no checkpoint yet
    (running,) = curves.read_fits(tmp_path / "a")
    assert curves.stop_epoch(running) is None
    assert "| running | 2.52 (normalised) | not recorded |" in curves.table([running])
    full = {**CONFIG, "value_epochs": 5}  # ran all its epochs: no early stop
    _fit(tmp_path / "b", ID, "causal", {"phase2_value": rows}, full, (1.0, 2.0))
    (done,) = curves.read_fits(tmp_path / "b")
    assert curves.stop_epoch(done) is None and "| no | 7.04 |" in curves.table([done])


def test_the_cli_writes_a_plot_per_method_and_the_table(tmp_path):
    causal = [{"epoch": i, "mean_value": v} for i, v in enumerate(VALUES)]
    cql = [{"epoch": i, "td_loss": 1.0 / (i + 1), "cql_penalty": 2.0} for i in range(3)]
    _fit(tmp_path, ID, "causal", {"phase2_value": causal}, CONFIG, (1.0, 2.0), COST)
    _fit(tmp_path, "ConfoundedWalker2d-v5-mask6", "cql", {"cql": cql}, {"epochs": 3}, (0.0, 1.0))
    out = tmp_path / "out"
    assert curves.main([str(tmp_path), "--out", str(out)]) == 0
    assert (out / "curves_causal.png").stat().st_size > 1000
    assert (out / "curves_cql.png").stat().st_size > 1000
    doc = (out / "fit_curves.md").read_text()
    assert "| `ConfoundedWalker2d-v5-mask6` | cql | cql 3 | - | - | not recorded |" in doc
    assert "![curves_causal](curves_causal.png)" in doc


def test_a_dir_without_fits_says_so(tmp_path):
    with pytest.raises(SystemExit, match="no <env_id>/<method>.run/ fit logs"):
        curves.read_fits(tmp_path)
