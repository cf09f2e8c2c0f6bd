"""Snapshot folders shared by the engines: swapped in whole, found after any crash.

A snapshot is built aside in ``snapshot.tmp`` and renamed into place; ``state.json``
is written last and marks it complete. A crash at any point leaves one complete
snapshot: ``snapshot``, or ``snapshot.old`` when the swap was cut short.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

__all__ = ["SNAPSHOT", "write_snapshot", "find_snapshot", "snapshot_step"]

SNAPSHOT, SNAPSHOT_TMP, SNAPSHOT_OLD = "snapshot", "snapshot.tmp", "snapshot.old"


def write_snapshot(directory: Path, fill: Callable[[Path], None]) -> None:
    """Make ``directory/snapshot`` from ``fill(tmp)``, which must write ``state.json`` last."""
    tmp, cur, old = directory / SNAPSHOT_TMP, directory / SNAPSHOT, directory / SNAPSHOT_OLD
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    fill(tmp)
    if cur.exists():
        shutil.rmtree(old, ignore_errors=True)
        cur.rename(old)
    tmp.rename(cur)
    shutil.rmtree(old, ignore_errors=True)


def find_snapshot(directory: Path) -> Path | None:
    """The newest complete snapshot of a run directory (the old one if a swap was cut short)."""
    for name in (SNAPSHOT, SNAPSHOT_OLD):
        if (directory / name / "state.json").is_file():
            return directory / name
    return None


def snapshot_step(snapshot: Path | None) -> int:
    """The step a snapshot resumes at (its ``state.json``), or 0 for no snapshot."""
    if snapshot is None:
        return 0
    return int(json.loads((snapshot / "state.json").read_text())["timesteps"])
