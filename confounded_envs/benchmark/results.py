"""The results tree and its CSV files; shared by our runner and anyone else's algorithm.

Layout::

    OUT/<env>/<method>/seed<k>/
        config.json   # the run's settings (ours: RunConfig + what was applied)
        eval.csv      # timesteps, mean_return, std_return, return_0 .. return_{n-1}
        train.csv     # timesteps, episode, return (true), length, shaped_return
        done.json     # written when the run reached its budget
        snapshot/     # model.zip, replay_buffer.pkl, state.json (our runner only)

``summarize`` reads only ``eval.csv``: write it with :class:`ResultWriter` and
your algorithm appears in the tables next to ours.

Every row is validated when read (:func:`read_result_csv`): the header's column count,
finite numbers, whole step counts, steps increasing. A damaged row is an error naming
the file and line, never a silent fake evaluation. Rows are written as one whole line
per ``write`` call, so a crash leaves at most a row without its line end, which a
resume drops.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from confounded_envs.atomic import write_json_atomic, write_text_atomic
from confounded_envs.errors import UserError

__all__ = [
    "EVAL_FILE",
    "TRAIN_FILE",
    "DONE_FILE",
    "ResultTable",
    "ResultWriter",
    "read_result_csv",
    "run_dir",
    "read_done",
]

EVAL_FILE, TRAIN_FILE, DONE_FILE, CONFIG_FILE = "eval.csv", "train.csv", "done.json", "config.json"
EVAL_COLUMNS = ["timesteps", "mean_return", "std_return"]  # then return_0 .. return_{n-1}
TRAIN_COLUMNS = ["timesteps", "episode", "return", "length", "shaped_return"]
# Columns that hold counts.
_INT_COLUMNS = {"timesteps", "episode", "length"}
_FIX = (
    "delete that line (a run of our runner: rerun the same command, it resumes from its "
    "last snapshot and rewrites the rows after it)"
)


def run_dir(out: str | Path, env: str, method: str, seed: int) -> Path:
    """``OUT/<env>/<method>/seed<k>``."""
    return Path(out) / env / method / f"seed{seed}"


def read_done(directory: str | Path) -> dict[str, Any] | None:
    """The done marker of a run directory, or ``None`` when the run has not finished."""
    p = Path(directory) / DONE_FILE
    if not p.is_file():
        return None
    try:
        done = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        done = e
    if not isinstance(done, dict) or not isinstance(done.get("timesteps"), int):
        raise UserError(
            f"{p} is damaged (want a JSON object with an integer 'timesteps'); delete it and "
            "rerun the same command: the run resumes from its last snapshot"
        )
    return done


_write_atomic = write_text_atomic  # the shared write-then-rename (confounded_envs.atomic)


# -- reading ---------------------------------------------------------------------------
@dataclass
class ResultTable:
    """A validated ``eval.csv`` or ``train.csv``.

    Attributes:
        header: the column names.
        values: one row per data line, as floats (shape ``(rows, columns)``).
        lines: the data lines as written (with their line ends), for rewriting.
        partial: the last line when it lacks its line end (a cut write), else None;
            not in ``values``.
    """

    header: list[str]
    values: np.ndarray
    lines: list[str]
    partial: str | None = None

    def column(self, name: str) -> np.ndarray:
        return self.values[:, self.header.index(name)]


def _fields(line: str) -> list[str]:
    return next(csv.reader([line.rstrip("\r\n")]), [])


def _row(path: Path, lineno: int, line: str, header: list[str], cut: bool) -> list[float]:
    """The numbers of one data line, or a UserError naming the file, line and fix."""
    where = f"{path}, line {lineno}" + (" (the last line, cut short: no line end)" if cut else "")
    fields = _fields(line)
    if len(fields) != len(header):
        raise UserError(
            f"{where}: {len(fields)} field{'s' * (len(fields) != 1)} where the header has "
            f"{len(header)}: a damaged row; {_FIX}"
        )
    values = []
    for name, text in zip(header, fields, strict=True):
        try:
            x = float(text)
        except ValueError:
            x = math.nan
        if not math.isfinite(x) or (name in _INT_COLUMNS and not x.is_integer()):
            kind = "a whole number" if name in _INT_COLUMNS else "a finite number"
            raise UserError(f"{where}: {name} is {text!r}, not {kind}; {_FIX}")
        values.append(x)
    return values


def read_result_csv(path: str | Path, partial: str = "error") -> ResultTable:
    """Read and validate a results CSV (``eval.csv``, ``train.csv`` or one like them).

    Args:
        path: the file; needs a header with a ``timesteps`` column.
        partial: what to do with a last line that lacks its line end: ``"error"``
            (validate it like the others and keep it: a hand-written file may end so),
            or ``"drop"`` (a cut write of our writer: leave it out, in ``.partial``).

    Raises:
        UserError: naming the file and line of a row with the wrong number of fields,
            a value that is not a finite number (or a whole number for counts), or
            timesteps that do not increase; and how to fix it.
    """
    path = Path(path)
    with path.open(newline="") as f:
        lines = f.readlines()
    if not lines or (partial == "drop" and not lines[0].endswith("\n")):
        # Empty, or only a header cut short: no row was written whole.
        return ResultTable([], np.empty((0, 0)), [], lines[0] if lines else None)
    header = _fields(lines[0])
    if "timesteps" not in header:
        raise UserError(f"{path}, line 1: the header {header} has no 'timesteps' column")
    cut = None
    if len(lines) > 1 and not lines[-1].endswith("\n"):
        cut = lines[-1] if partial == "drop" else None
    data = [
        (i, line)
        for i, line in enumerate(lines[1 : len(lines) - (cut is not None)], start=2)
        if line.strip()
    ]
    rows = [_row(path, i, ln, header, cut=not ln.endswith("\n")) for i, ln in data]
    values = np.array(rows, dtype=np.float64).reshape(len(rows), len(header))
    _check_order(path, values[:, header.index("timesteps")], [i for i, _ in data])
    return ResultTable(header, values, [ln for _, ln in data], cut)


def _check_order(path: Path, steps: np.ndarray, linenos: list[int]) -> None:
    # Evaluations: one per step. Training episodes: several envs may end one at a step.
    strict = path.name != TRAIN_FILE
    back = np.diff(steps) <= 0 if strict else np.diff(steps) < 0
    if back.any():
        i = int(np.argmax(back)) + 1  # the row whose step does not increase
        raise UserError(
            f"{path}, line {linenos[i]}: timesteps {steps[i]:.0f} after {steps[i - 1]:.0f} "
            f"(they must {'strictly ' if strict else ''}increase); {_FIX}"
        )


def _csv_line(row: Sequence[Any]) -> str:
    buf = io.StringIO()
    csv.writer(buf).writerow(row)  # csv's own line end (\r\n), as files written before
    return buf.getvalue()


class ResultWriter:
    """Appends evaluations and training episodes of one run.

    Each row goes to the file as one complete line in one ``write`` call, so a crash
    or a reader never meets half a row; :meth:`sync` makes the rows durable (our
    runner calls it before each snapshot).

    Args:
        out: root of the results tree (``--out`` of the runner).
        env: the env ID (for a full-state run: the base task, e.g. ``"Hopper-v5"``).
        method: the row name in the tables (e.g. ``"my_algo"``).
        seed: the run's seed.
        fresh: start over, deleting this run's earlier CSVs and done marker.
    """

    def __init__(self, out: str | Path, env: str, method: str, seed: int, fresh: bool = False):
        self.dir = run_dir(out, env, method, seed)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.eval_path = self.dir / EVAL_FILE
        self.train_path = self.dir / TRAIN_FILE
        if fresh:
            for name in (EVAL_FILE, TRAIN_FILE, DONE_FILE):
                (self.dir / name).unlink(missing_ok=True)
        # The header of each file this writer has checked (and the file's last line end).
        self._headers: dict[Path, list[str]] = {}

    # -- writing ---------------------------------------------------------------
    def write_eval(self, timesteps: int, returns: Sequence[float] | np.ndarray) -> None:
        """One evaluation: its episode returns at ``timesteps`` environment steps."""
        r = np.asarray(returns, dtype=np.float64)
        if r.ndim != 1 or r.size == 0:
            raise UserError(
                f"returns must be a non-empty 1-D sequence of episode returns, got shape "
                f"{r.shape}; pass one float per evaluation episode."
            )
        if not np.isfinite(r).all():
            raise UserError(
                f"returns must be finite, got {r.tolist()}; check the policy and the env."
            )
        header = EVAL_COLUMNS + [f"return_{i}" for i in range(r.size)]
        row = [int(timesteps), float(r.mean()), float(r.std())] + [float(x) for x in r]
        self._append(self.eval_path, header, row)

    def write_train_episode(
        self, timesteps: int, episode: int, ret: float, length: int, shaped_return: float
    ) -> None:
        """One finished training episode: true return and the (shaped) return the learner saw."""
        row = [int(timesteps), int(episode), float(ret), int(length), float(shaped_return)]
        self._append(self.train_path, TRAIN_COLUMNS, row)

    def sync(self) -> None:
        """Flush the CSVs to disk (fsync): rows written so far survive a power cut."""
        for path in (self.eval_path, self.train_path):
            if path.is_file():
                fd = os.open(path, os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)

    def save_config(self, config: dict[str, Any]) -> None:
        """Write ``config.json`` (the one writer of it)."""
        write_json_atomic(self.dir / CONFIG_FILE, config)

    def mark_done(self, timesteps: int, **extra: Any) -> None:
        """Mark the run finished at ``timesteps`` (a rerun with that budget skips it)."""
        _write_atomic(
            self.dir / DONE_FILE, json.dumps({"timesteps": int(timesteps), **extra}, indent=2)
        )

    # -- resuming --------------------------------------------------------------
    def truncate(self, timesteps: int) -> None:
        """Drop rows logged after ``timesteps`` (work a stopped run did after its snapshot).

        A last row without its line end (a write the stop cut short) is dropped too;
        any other damaged row raises a :class:`UserError` naming its file and line.
        """
        for path in (self.eval_path, self.train_path):
            if not path.is_file():
                continue
            table = read_result_csv(path, partial="drop")
            if not table.header:  # nothing whole: the writer starts the file again
                _write_atomic(path, "", sync=True)
                continue
            with path.open(newline="") as f:
                head = f.readline()
            steps = table.column("timesteps")
            kept = [line for line, t in zip(table.lines, steps, strict=True) if t <= timesteps]
            _write_atomic(path, head + "".join(kept), sync=True)
        self._headers.clear()

    def last_eval_timesteps(self) -> int | None:
        if not self.eval_path.is_file():
            return None
        table = read_result_csv(self.eval_path)
        return int(table.column("timesteps")[-1]) if len(table.values) else None

    def count_train_episodes(self) -> int:
        if not self.train_path.is_file():
            return 0
        return len(read_result_csv(self.train_path).values)

    def _append(self, path: Path, header: list[str], row: list[Any]) -> None:
        new = not path.is_file() or path.stat().st_size == 0
        if path in self._headers and self._headers[path] != header:
            raise UserError(
                f"{path} has columns {self._headers[path]}, this row needs {header}; "
                "write the same number of returns at every evaluation."
            )
        if not new and path not in self._headers:
            self._check_appendable(path, header)
        data = (_csv_line(header) if new else "") + _csv_line(row)
        # One write of whole lines on an O_APPEND descriptor: no half rows, even on a crash.
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            buf = data.encode()
            while buf:
                buf = buf[os.write(fd, buf) :]
        finally:
            os.close(fd)
        self._headers[path] = header

    @staticmethod
    def _check_appendable(path: Path, header: list[str]) -> None:
        with path.open("rb") as f:
            old = _fields(f.readline().decode())
            f.seek(-1, os.SEEK_END)
            ends_whole = f.read(1) == b"\n"
        if old != header:
            raise UserError(
                f"{path} has columns {old}, this row needs {header}; it was written by a "
                "run with other settings: use another output dir, or remove it to start over."
            )
        if not ends_whole:
            raise UserError(
                f"{path} ends without a line end, as a row cut short does: if its last "
                "row is complete, end it with a newline, else delete it (a run of our "
                "runner: rerun the same command to resume)"
            )
