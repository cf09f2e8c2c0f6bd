"""Write-then-rename for the files ``potentials`` writes, a full disk as one clear error.

:mod:`confounded_envs.atomic` owns the rule (a file is replaced whole or not at all,
even when a job is killed); this adds :mod:`potentials.diskfull`'s message around it,
so a full disk names the file and what to do, and leaves no ``.tmp`` behind.

Example:
    >>> import json, tempfile
    >>> from pathlib import Path
    >>> p = Path(tempfile.mkdtemp()) / "state.json"
    >>> atomic_json(p, {"timesteps": 10})
    >>> json.loads(p.read_text())
    {'timesteps': 10}
    >>> with replaced_via(p, p.with_suffix(".tmp")) as tmp:
    ...     _ = tmp.write_text("{}")  # p is replaced whole, or not at all
    >>> p.read_text()
    '{}'
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from confounded_envs.atomic import replaced_via as _replaced_via
from potentials.diskfull import disk_full_is_user_error

__all__ = ["atomic_json", "replaced_via"]


@contextmanager
def replaced_via(path: Path, tmp: Path) -> Iterator[Path]:
    """Write ``tmp`` in the block, then rename it onto ``path``: a kill never leaves half a
    file at ``path``. A full disk is :func:`~potentials.diskfull.disk_full_is_user_error`'s,
    ``tmp`` removed; on any error ``path`` keeps what it held.
    """
    with disk_full_is_user_error(path, cleanup=[tmp]), _replaced_via(path, tmp) as t:
        yield t


def atomic_json(path: Path, data: dict[str, Any]) -> None:
    """``data`` as JSON into ``path`` via ``<stem>.tmp`` (the collect work dir's state
    files), so a kill never leaves half a file."""
    with replaced_via(path, path.with_suffix(".tmp")) as tmp:
        tmp.write_text(json.dumps(data, indent=1, sort_keys=True))
