"""Small helpers every collect step uses: the log line, the command, atomic JSON."""

from __future__ import annotations

import json
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from potentials.diskfull import replaced_via

__all__ = ["AUTHOR", "atomic_json", "command", "log", "returns"]

AUTHOR = "confounded-envs (potentials.collect)"


def log(msg: str) -> None:
    print(f"[collect {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def command() -> str:
    """The command line that made a dataset, stored in its metadata."""
    return "python -m potentials.collect " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def atomic_json(path: Path, data: dict) -> None:
    """Write via a ``.tmp`` and rename, so a kill never leaves half a file."""
    with replaced_via(path, path.with_suffix(".tmp")) as tmp:
        tmp.write_text(json.dumps(data, indent=1, sort_keys=True))


def returns(episodes: Sequence[dict]) -> np.ndarray:
    """Undiscounted return of each episode."""
    return np.array([float(np.sum(e["rewards"])) for e in episodes])
