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
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["EVAL_FILE", "TRAIN_FILE", "DONE_FILE", "ResultWriter", "run_dir", "read_done"]

EVAL_FILE, TRAIN_FILE, DONE_FILE, CONFIG_FILE = "eval.csv", "train.csv", "done.json", "config.json"
TRAIN_COLUMNS = ["timesteps", "episode", "return", "length", "shaped_return"]


def run_dir(out: str | Path, env: str, method: str, seed: int) -> Path:
    """``OUT/<env>/<method>/seed<k>``."""
    return Path(out) / env / method / f"seed{seed}"


def read_done(directory: str | Path) -> dict[str, Any] | None:
    """The done marker of a run directory, or ``None`` when the run has not finished."""
    p = Path(directory) / DONE_FILE
    return json.loads(p.read_text()) if p.is_file() else None


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


class ResultWriter:
    """Appends evaluations and training episodes of one run, flushing every row.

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

    # -- writing ---------------------------------------------------------------
    def write_eval(self, timesteps: int, returns: Sequence[float]) -> None:
        """One evaluation: its episode returns at ``timesteps`` environment steps."""
        r = np.asarray(returns, dtype=np.float64)
        if r.ndim != 1 or r.size == 0:
            raise ValueError("returns must be a non-empty 1-D sequence of episode returns")
        header = ["timesteps", "mean_return", "std_return"] + [f"return_{i}" for i in range(r.size)]
        row = [int(timesteps), float(r.mean()), float(r.std())] + [float(x) for x in r]
        self._append(self.eval_path, header, row)

    def write_train_episode(
        self, timesteps: int, episode: int, ret: float, length: int, shaped_return: float
    ) -> None:
        """One finished training episode: true return and the (shaped) return the learner saw."""
        row = [int(timesteps), int(episode), float(ret), int(length), float(shaped_return)]
        self._append(self.train_path, TRAIN_COLUMNS, row)

    def save_config(self, config: dict[str, Any]) -> None:
        _write_atomic(self.dir / CONFIG_FILE, json.dumps(config, indent=2, sort_keys=True) + "\n")

    def mark_done(self, timesteps: int, **extra: Any) -> None:
        """Mark the run finished at ``timesteps`` (a rerun with that budget skips it)."""
        _write_atomic(
            self.dir / DONE_FILE, json.dumps({"timesteps": int(timesteps), **extra}, indent=2)
        )

    # -- resuming --------------------------------------------------------------
    def truncate(self, timesteps: int) -> None:
        """Drop rows logged after ``timesteps`` (work a stopped run did after its snapshot)."""
        for path in (self.eval_path, self.train_path):
            if not path.is_file():
                continue
            with path.open(newline="") as f:
                rows = list(csv.reader(f))
            kept = rows[:1] + [r for r in rows[1:] if r and int(r[0]) <= timesteps]
            tmp = path.with_name(path.name + ".tmp")
            with tmp.open("w", newline="") as f:
                csv.writer(f).writerows(kept)
            os.replace(tmp, path)

    def last_eval_timesteps(self) -> int | None:
        if not self.eval_path.is_file():
            return None
        with self.eval_path.open(newline="") as f:
            rows = [r for r in csv.reader(f)][1:]
        return int(rows[-1][0]) if rows else None

    def count_train_episodes(self) -> int:
        if not self.train_path.is_file():
            return 0
        with self.train_path.open(newline="") as f:
            return max(sum(1 for _ in f) - 1, 0)

    @staticmethod
    def _append(path: Path, header: list[str], row: list[Any]) -> None:
        new = not path.is_file() or path.stat().st_size == 0
        if not new:
            with path.open(newline="") as f:
                old = next(csv.reader(f), [])
            if old != header:
                raise ValueError(f"{path} has columns {old}, this row needs {header}")
        with path.open("a", newline="") as f:
            w = csv.writer(f)
            if new:
                w.writerow(header)
            w.writerow(row)
