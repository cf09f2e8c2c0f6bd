"""Results CSVs: rows validated on read, written whole, a cut last row dropped on resume."""

from __future__ import annotations

import types

import pytest

from confounded_envs.benchmark import ResultWriter, results
from confounded_envs.benchmark.config import RunConfig
from confounded_envs.benchmark.engines import sb3 as runner
from confounded_envs.benchmark.results import read_done, read_result_csv
from confounded_envs.benchmark.summarize import SummaryOptions, load_evals, summarize
from confounded_envs.errors import UserError

ENV = "ConfoundedHopper-v5-mask2"
GOOD = "300,5.0,0.0,5.0,5.0\r\n"  # a valid 4th line for the two-episode files below


def _writer(tmp_path, seed=0) -> ResultWriter:
    """Evaluations at steps 100 and 200 (two episodes each), one training episode."""
    w = ResultWriter(tmp_path, ENV, "none", seed)
    w.write_eval(100, [1.0, 3.0])
    w.write_eval(200, [2.0, 2.0])
    w.write_train_episode(150, 0, 5.0, 10, 6.0)
    return w


def _append(path, text: str) -> None:
    with path.open("a", newline="") as f:
        f.write(text)


@pytest.mark.parametrize(
    ("row", "message"),
    [
        ("4000,12", "2 fields where the header has 5"),  # the cut write
        ("15\r\n", "1 field where the header has 5"),
        ("300,inf,0.0,5.0,5.0\r\n", "mean_return is 'inf', not a finite number"),
        ("300,abc,0.0,5.0,5.0\r\n", "mean_return is 'abc', not a finite number"),
        ("300.5,5.0,0.0,5.0,5.0\r\n", "timesteps is '300.5', not a whole number"),
        ("200,5.0,0.0,5.0,5.0\r\n", "timesteps 200 after 200 .they must strictly increase"),
        ("150,5.0,0.0,5.0,5.0\r\n", "timesteps 150 after 200"),
    ],
)
def test_summarize_rejects_a_damaged_eval_row_naming_file_line_and_fix(tmp_path, row, message):
    w = _writer(tmp_path)
    _append(w.eval_path, row)
    with pytest.raises(UserError, match=message) as e:
        summarize(tmp_path, opts=SummaryOptions(ci=False), plots=False)
    assert f"{w.eval_path}, line 4" in str(e.value)
    assert "delete that line" in str(e.value) and "rerun the same command" in str(e.value)


def test_a_valid_last_row_without_line_end_is_read(tmp_path):
    """Hand-written files often end so; only a row that fails the checks is refused."""
    w = _writer(tmp_path)
    _append(w.eval_path, GOOD.rstrip())
    assert load_evals(tmp_path)["timesteps"].tolist() == [100, 200, 300]


def test_a_cut_last_row_says_so(tmp_path):
    w = _writer(tmp_path)
    _append(w.eval_path, "4000,12")
    with pytest.raises(UserError, match="cut short"):
        load_evals(tmp_path)


def test_truncate_drops_a_cut_last_row_and_the_run_goes_on(tmp_path):
    w = _writer(tmp_path)
    _append(w.eval_path, "15")  # int("15") <= 1000 once made it a fake evaluation
    _append(w.train_path, "3")
    w.truncate(1000)
    assert w.last_eval_timesteps() == 200 and w.count_train_episodes() == 1
    assert w.eval_path.read_bytes().endswith(b"\r\n")
    w.write_eval(300, [5.0, 5.0])
    assert load_evals(tmp_path)["timesteps"].tolist() == [100, 200, 300]


def test_truncate_of_a_file_cut_inside_its_header_starts_it_again(tmp_path):
    w = ResultWriter(tmp_path, ENV, "none", 0)
    w.eval_path.write_text("timesteps,mean_ret")  # the first write, cut short
    w.truncate(1000)
    w.write_eval(100, [1.0, 1.0])
    assert load_evals(tmp_path)["timesteps"].tolist() == [100]


def test_truncate_refuses_a_damaged_row_that_is_not_the_last_write(tmp_path):
    w = _writer(tmp_path)
    _append(w.eval_path, "15\r\n" + GOOD)
    with pytest.raises(UserError, match=r"eval.csv, line 4: 1 field where"):
        w.truncate(1000)


def test_truncate_keeps_rows_up_to_the_snapshot(tmp_path):
    w = _writer(tmp_path)
    w.write_train_episode(250, 1, 7.0, 10, 8.0)
    w.truncate(150)
    assert w.last_eval_timesteps() == 100 and w.count_train_episodes() == 1


def test_writer_refuses_to_glue_a_row_onto_a_cut_one(tmp_path):
    w = _writer(tmp_path)
    _append(w.eval_path, "4000,12")
    w2 = ResultWriter(tmp_path, ENV, "none", 0)
    with pytest.raises(UserError, match="ends without a line end.*else delete it"):
        w2.write_eval(300, [1.0, 1.0])
    assert w.eval_path.read_text().endswith("4000,12")  # nothing was appended


def test_train_rows_may_share_a_step_but_not_go_back(tmp_path):
    w = _writer(tmp_path)
    w.write_train_episode(150, 1, 5.0, 10, 6.0)  # two envs ending an episode at one step
    assert w.count_train_episodes() == 2
    _append(w.train_path, "100,2,5.0,10,6.0\r\n")
    with pytest.raises(UserError, match="line 4: timesteps 100 after 150"):
        read_result_csv(w.train_path)
    (tmp_path / "counts.csv").write_text("timesteps,episode\n1,1.5\n")
    with pytest.raises(UserError, match="line 2: episode is '1.5', not a whole number"):
        read_result_csv(tmp_path / "counts.csv")


def test_each_row_is_one_write_of_whole_lines(tmp_path, monkeypatch):
    calls: list[bytes] = []
    real_write = results.os.write

    def spy(fd, data):
        calls.append(bytes(data))
        return real_write(fd, data)

    monkeypatch.setattr(results.os, "write", spy)
    w = ResultWriter(tmp_path, ENV, "none", 0)
    w.write_eval(100, [1.0] * 50)  # a long row: header and row still in one call
    w.write_train_episode(150, 0, 5.0, 10, 6.0)
    assert len(calls) == 2
    assert calls[0] == w.eval_path.read_bytes() and calls[0].count(b"\r\n") == 2
    assert calls[1] == w.train_path.read_bytes()


def test_writer_rejects_non_finite_returns(tmp_path):
    with pytest.raises(ValueError, match="finite"):
        ResultWriter(tmp_path, ENV, "none", 0).write_eval(100, [1.0, float("nan")])


def test_snapshot_fsyncs_the_rows_before_it(tmp_path, monkeypatch):
    w = _writer(tmp_path)
    synced: list[int] = []
    monkeypatch.setattr(results.os, "fsync", lambda fd: synced.append(fd))
    order: list[str] = []
    monkeypatch.setattr(w, "sync", lambda real=w.sync: (order.append("sync"), real()))
    monkeypatch.setattr(runner, "save_snapshot", lambda *a: order.append("snapshot"))
    cfg = RunConfig(env_id=ENV, method="none", seed=0, out=str(tmp_path))
    from confounded_envs.benchmark.runner import JobContext

    job = types.SimpleNamespace(cfg=cfg, writer=w, eval_env=None, tb=None)
    job.sync = lambda: JobContext.sync(job)  # the real JobContext.sync: CSVs, then TensorBoard
    cb = runner.ProtocolCallback(job, episodes=1)
    cb.model = types.SimpleNamespace(num_timesteps=200)
    cb._snapshot_due_now = True
    cb._flush()
    assert order == ["sync", "snapshot"] and len(synced) == 2  # eval.csv and train.csv


@pytest.mark.parametrize("text", ['{"timesteps": 10', "[]", '{"steps": 10}', '{"timesteps": "10"}'])
def test_a_damaged_done_marker_is_one_error_naming_the_file(tmp_path, text):
    (tmp_path / "done.json").write_text(text)
    with pytest.raises(UserError, match=r"done\.json is damaged .* delete it and rerun"):
        read_done(tmp_path)
    (tmp_path / "done.json").write_text('{"timesteps": 10, "wall_s": 3.0}')
    assert read_done(tmp_path) == {"timesteps": 10, "wall_s": 3.0}
