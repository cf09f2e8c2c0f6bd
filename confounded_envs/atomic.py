"""Write-then-rename: a file is replaced whole or not at all, even when a job is killed.

The one owner of this rule for both packages (``confounded_envs`` never imports
``potentials``; ``potentials.diskfull`` adds its disk-full message around it).

    >>> import json, tempfile
    >>> from pathlib import Path
    >>> p = Path(tempfile.mkdtemp()) / "state.json"
    >>> write_json_atomic(p, {"timesteps": 10})
    >>> json.loads(p.read_text())
    {'timesteps': 10}
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

__all__ = ["replaced_via", "write_text_atomic", "write_json_atomic"]


@contextmanager
def replaced_via(path: Path, tmp: Path) -> Iterator[Path]:
    """Write ``tmp`` in the block, then rename it onto ``path``. On an error in the block
    ``tmp`` is removed and ``path`` keeps what it held."""
    try:
        yield tmp
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    os.replace(tmp, path)


def write_text_atomic(path: Path, text: str, sync: bool = False) -> None:
    """``text`` into ``path`` via ``<name>.tmp``; ``sync``: fsync before the rename."""
    with replaced_via(path, path.with_name(path.name + ".tmp")) as tmp:
        with tmp.open("w", newline="") as f:
            f.write(text)
            if sync:
                f.flush()
                os.fsync(f.fileno())


def write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    """``data`` as indented, key-sorted JSON (``config.json``, done markers, state files)."""
    write_text_atomic(path, json.dumps(data, indent=2, sort_keys=True) + "\n")
