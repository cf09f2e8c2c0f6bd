"""What collect shows and logs: the log line, a SAC training run's tqdm bar and
``train_log.csv``."""

from __future__ import annotations

import csv
import io
import sys
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from confounded_envs.atomic import write_text_atomic
from confounded_envs.errors import UserError

__all__ = ["CsvLog", "log", "make_bar", "make_progress_callback"]


def log(msg: str) -> None:
    """One line of collect's log, ``[collect HH:MM:SS] msg``."""
    print(f"[collect {time.strftime('%H:%M:%S')}] {msg}", flush=True)


class CsvLog:
    """train_log.csv: one row per finished training episode."""

    FIELDS = ["timesteps", "episode_return", "episode_length", "mean_recent_return", "wall_s"]

    def __init__(self, path: Path, resume_at: int, window: int = 10):
        self.path = path
        self.recent: deque[float] = deque(maxlen=window)
        # drop rows past the checkpoint we resume from
        rows = [r for r in _read_rows(path) if int(r["timesteps"]) <= resume_at]
        text = io.StringIO()
        w = csv.DictWriter(text, self.FIELDS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
        write_text_atomic(path, text.getvalue())  # a kill here keeps the old log whole
        self.recent.extend(float(r["episode_return"]) for r in rows[-window:])
        self.t0 = time.time() - (float(rows[-1]["wall_s"]) if rows else 0.0)

    def add(self, timesteps: int, ret: float, length: int) -> float:
        self.recent.append(ret)
        mean = float(np.mean(self.recent))
        with self.path.open("a", newline="") as f:
            csv.writer(f).writerow(
                [timesteps, f"{ret:.3f}", length, f"{mean:.3f}", f"{time.time() - self.t0:.1f}"]
            )
        return mean

    @property
    def mean(self) -> float:
        """The mean of the recent returns logged (of all of them before the window fills)."""
        return float(np.mean(self.recent)) if self.recent else float("nan")

    @property
    def full_mean(self) -> float:
        """The mean of the last ``window`` returns; NaN until there are that many, so that
        no target is judged on a lucky first episode or two."""
        full = len(self.recent) == self.recent.maxlen
        return float(np.mean(self.recent)) if full else float("nan")


def _read_rows(path: Path) -> list[dict[str, str]]:
    """``train_log.csv``'s rows, each with every field a number. The last row alone may be
    torn (a kill during its append): it is dropped, as the checkpoint resumed from is
    before it. A bad row before the last is damage, and a one-line error."""
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))

    def whole(r: dict[str, str]) -> bool:
        try:
            return all(np.isfinite(float(r[k])) for k in CsvLog.FIELDS) and None not in r
        except (KeyError, TypeError, ValueError):
            return False

    if rows and not whole(rows[-1]):
        rows = rows[:-1]
    bad = next((i for i, r in enumerate(rows) if not whole(r)), None)
    if bad is not None:
        raise UserError(
            f"{path} is damaged at data row {bad + 1}; delete the rows from there on (or the "
            "file) and rerun the same command: training resumes from its checkpoint"
        )
    return rows


def make_bar(enabled: bool, done: int, total: int, desc: str) -> Any:
    """A tqdm bar, or None when disabled or already done."""
    if not enabled or done >= total:
        return None
    from tqdm import tqdm

    return tqdm(
        total=total,
        initial=done,
        unit="step",
        desc=desc,
        # Rare refreshes when logging to a file, so the log stays readable.
        mininterval=1.0 if sys.stderr.isatty() else 30.0,
        dynamic_ncols=True,
    )


def make_progress_callback(
    bar: Any, log: CsvLog, at_episode_end: Callable[[Any], bool] | None = None
) -> Any:
    """An SB3 callback that feeds ``bar`` and ``log`` at the end of each episode.

    ``at_episode_end(model)``, called after the log has the episode, returning False
    stops ``learn`` there. Why it should return False only when training is over: SB3
    returns from that step before storing its transition, and the next ``learn`` would
    start from the stale last observation.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    class Progress(BaseCallback):
        """tqdm bar (steps, recent mean return) and the CSV log."""

        def _on_step(self) -> bool:
            go_on = True
            for info in self.locals.get("infos", []):
                if "episode" in info:
                    mean = log.add(
                        self.num_timesteps, float(info["episode"]["r"]), int(info["episode"]["l"])
                    )
                    if bar is not None:
                        bar.set_postfix(ret=f"{mean:.0f}", refresh=False)
                    if at_episode_end is not None:
                        go_on = at_episode_end(self.model) and go_on
            if bar is not None:
                bar.update(self.num_timesteps - bar.n)
            return go_on

    return Progress()
