"""``--tensorboard-log``: the CSVs' numbers as TensorBoard scalars, one run per run folder."""

from __future__ import annotations

import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import confounded_envs  # noqa: F401
from confounded_envs.benchmark.cli import main
from confounded_envs.benchmark.config import RunConfig, SACConfig
from confounded_envs.benchmark.engines import run_job
from confounded_envs.benchmark.engines import sb3 as sb3_engine
from confounded_envs.benchmark.engines.batched import runner as batched_engine
from confounded_envs.benchmark.tensorboard import TensorBoardLog, check_log_dir
from confounded_envs.errors import UserError

pytest.importorskip("tensorboard", reason="tensorboard is in the dev extra")
from tensorboard.backend.event_processing.event_accumulator import (  # noqa: E402
    EventAccumulator,
)

ENV = "ConfoundedHopper-v5-mask2"
TINY_SAC = SACConfig(batch_size=16, net_arch=[16, 16], buffer_size=2_000, learning_starts=40)
TINY = dict(
    total_steps=200, eval_every=50, eval_episodes=2, snapshot_every=100, max_episode_steps=30
)
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _scalars(directory: Path) -> dict[str, list[tuple[int, float]]]:
    acc = EventAccumulator(str(directory))
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def _cfg(tmp_path: Path, engine: str, **kw) -> RunConfig:
    return RunConfig(ENV, "constant", 0, out=str(tmp_path / "runs"), engine=engine,
                     tensorboard_log=str(tmp_path / "tb"), sac=replace(TINY_SAC),
                     **{**TINY, **kw})  # fmt: skip


@pytest.mark.parametrize("engine", ["sb3", "batched"])
def test_scalars_match_the_csvs_on_both_engines(tmp_path, monkeypatch, engine):
    for module in (sb3_engine, batched_engine):
        monkeypatch.setattr(module, "LOSS_EVERY", 50)
    cfg = _cfg(tmp_path, engine)
    assert run_job(cfg).status == "finished"
    run = Path(cfg.out) / ENV / "constant" / "seed0"
    tb = _scalars(tmp_path / "tb" / ENV / "constant" / "seed0")  # named like the run folder

    ev = pd.read_csv(run / "eval.csv")
    assert [s for s, _ in tb["eval/return_mean"]] == ev["timesteps"].tolist()
    np.testing.assert_allclose([v for _, v in tb["eval/return_mean"]], ev["mean_return"],
                               rtol=1e-5)  # fmt: skip
    tr = pd.read_csv(run / "train.csv")
    np.testing.assert_allclose([v for _, v in tb["train/episode_return"]], tr["return"],
                               rtol=1e-5, atol=1e-5)  # fmt: skip
    np.testing.assert_allclose([v for _, v in tb["train/episode_shaped_return"]],
                               tr["shaped_return"], rtol=1e-5, atol=1e-5)  # fmt: skip
    mean = (tr["shaped_return"] - tr["return"]) / tr["length"]
    np.testing.assert_allclose([v for _, v in tb["train/shaping_mean"]], mean,
                               rtol=1e-4, atol=1e-5)  # fmt: skip
    assert all(v >= 0 for _, v in tb["train/shaping_std"])
    # Losses every LOSS_EVERY steps once learning has started (step 40).
    assert [s for s, _ in tb["losses/critic_loss"]] == [50, 100, 150, 200]
    assert "losses/actor_loss" in tb


def test_shaping_std_is_the_per_step_std_of_the_shaping_term(tmp_path):
    terms, true = np.array([0.5, -1.0, 2.0, 0.25]), np.array([1.0, 1.0, 0.5, 0.0])
    log = TensorBoardLog(tmp_path, "E", "m", 3)
    log.episode(10, true.sum(), 4, (true + terms).sum(), float((terms**2).sum()))
    log.close()
    tb = _scalars(tmp_path / "E" / "m" / "seed3")
    assert tb["train/shaping_mean"][0][1] == pytest.approx(terms.mean())
    assert tb["train/shaping_std"][0][1] == pytest.approx(terms.std(), rel=1e-6)
    assert tb["train/episode_length"] == [(10, 4.0)]


def test_a_resumed_run_purges_what_the_stopped_process_logged_after_its_snapshot(
    tmp_path, stop_sb3_before_snapshot
):
    cfg = _cfg(tmp_path, "sb3", keep_buffers=True)
    restore = stop_sb3_before_snapshot(200)
    with pytest.raises(KeyboardInterrupt):
        run_job(cfg)
    restore()
    assert run_job(cfg).resumed_from == 100
    tb = _scalars(tmp_path / "tb" / ENV / "constant" / "seed0")
    steps = [s for s, _ in tb["eval/return_mean"]]
    assert steps == [50, 100, 150, 200]  # the stopped process's 150 and 200 are gone
    ev = pd.read_csv(Path(cfg.out) / ENV / "constant" / "seed0" / "eval.csv")
    np.testing.assert_allclose([v for _, v in tb["eval/return_mean"]], ev["mean_return"],
                               rtol=1e-5)  # fmt: skip


def test_an_unwritable_directory_fails_before_training(tmp_path, capsys):
    if os.geteuid() == 0:
        blocked = tmp_path / "file"  # root writes anywhere: a file stands in the way
        blocked.write_text("")
        target = blocked / "tb"
    else:
        blocked = tmp_path / "ro"
        blocked.mkdir(mode=0o500)
        target = blocked / "tb"
    with pytest.raises(UserError, match=f"--tensorboard-log {target}: cannot write"):
        check_log_dir(target)
    out = tmp_path / "runs"
    code = main(["run", "--env", ENV, "--steps", "100", "--learning-starts", "10",
                 "--out", str(out), "--tensorboard-log", str(target)])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and "cannot write" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()  # nothing was trained


def test_without_tensorboard_the_error_names_the_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # import fails
    with pytest.raises(UserError, match=r"pip install \"confounded-envs\[tensorboard\]\""):
        check_log_dir(tmp_path / "tb")
