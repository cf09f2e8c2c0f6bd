"""A full disk as one clear error: which file, that the disk is full, and what to do.

Without this a full disk shows as ``RuntimeError: [enforce fail at
inline_container.cc:672] . unexpected pos 576 vs 534`` or ``... PytorchStreamWriter
failed writing file data/0: file write failed`` (torch.save), a ``SafetensorError``
``... I/O error: No space left on device (os error 28)`` (safetensors; older versions
say ``StorageFull``) or ``OSError: [Errno 28]`` (json, csv, numpy, SB3), and leaves a
half-written ``.tmp`` file behind.

Only these messages count: torch's zip writer raises other errors too (a bad name, a
bug), and those must keep their traceback rather than read as "disk full".

Example:
    >>> with disk_full_is_user_error(path, cleanup=[tmp]):  # doctest: +SKIP
    ...     torch.save(state, tmp)

Write-then-rename with this message around it is :mod:`potentials.atomic`'s.
"""

from __future__ import annotations

import errno
import re
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from confounded_envs.errors import UserError

__all__ = ["DiskFullError", "is_disk_full", "disk_full_is_user_error"]

# How each writer words ENOSPC when it does not raise an OSError with errno 28.
_MARKERS: tuple[str | re.Pattern[str], ...] = (
    "No space left on device",
    "StorageFull",  # safetensors (Rust io::ErrorKind)
    # torch.save's zip writer (caffe2/serialize/inline_container.cc): the first short
    # write is miniz's MZ_ZIP_FILE_WRITE_FAILED, the next one a position mismatch.
    "file write failed",
    re.compile(r"unexpected pos \d+ vs \d+"),
    "Disk quota exceeded",
)


class DiskFullError(UserError):
    """A write failed because the disk (or the user's quota) is full."""


def is_disk_full(error: BaseException) -> bool:
    """Whether ``error`` is a writer's way of saying the disk is full."""
    if isinstance(error, OSError) and error.errno in (errno.ENOSPC, errno.EDQUOT):
        return True
    text = str(error)
    return any(m in text if isinstance(m, str) else m.search(text) for m in _MARKERS)


@contextmanager
def disk_full_is_user_error(path: str | Path, cleanup: Iterable[str | Path] = ()) -> Iterator[None]:
    """Turn a disk-full error inside the block into :class:`DiskFullError` naming ``path``.

    ``cleanup``: partial files to delete when that happens (the ``.tmp`` being written), so
    the next run does not trip over them. Any other error passes through unchanged.
    """
    try:
        yield
    except Exception as e:
        if not is_disk_full(e):
            raise
        for p in cleanup:
            Path(p).unlink(missing_ok=True)
        where = Path(path).resolve().parent
        raise DiskFullError(
            f"disk full: could not write {path} ({type(e).__name__}: {e}). Free space on "
            f"the disk of {where} (df -h {where}) and rerun the same command to resume."
        ) from e


def __getattr__(name: str) -> Any:
    # replaced_via moved to potentials.atomic (one module for write-then-rename);
    # importable from here for one release.
    if name == "replaced_via":
        import warnings

        from potentials.atomic import replaced_via

        warnings.warn(
            "potentials.diskfull.replaced_via moved to potentials.atomic.replaced_via",
            DeprecationWarning,
            stacklevel=2,
        )
        return replaced_via
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
