"""Refusing to resume work made with other settings: one rule, one message.

A benchmark run, a potential fit and a dataset collection each save their settings
and, on a rerun, continue only when the settings that define the work are unchanged
(the budget may grow). Continuing otherwise would mix two experiments in one folder.
``confounded_envs`` never imports ``potentials``, so the rule lives here for both.

    >>> changed_settings({"lr": 1e-3, "steps": 10}, {"lr": 3e-4, "steps": 20}, mutable=["steps"])
    ['lr']
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from confounded_envs.errors import UserError

__all__ = [
    "LOCK_FILE",
    "changed_settings",
    "lock_work_dir",
    "MixedResumeError",
    "refuse_mixed_resume",
]


class MixedResumeError(UserError):
    """A rerun would continue a folder made with other settings."""


def changed_settings(
    saved: Mapping[str, Any],
    now: Mapping[str, Any],
    mutable: Iterable[str] = (),
    defaults: Mapping[str, Any] | None = None,
) -> list[str]:
    """The names of the settings that differ, sorted; ``mutable`` ones may change.

    ``defaults``: the settings' defaults, in the form ``saved`` has (e.g. JSON-decoded).
    A setting ``saved`` lacks (added since it was written, its default keeping the old
    behaviour) reads as its default.

        >>> now = {"lr": 1e-3, "rule": "paper"}
        >>> changed_settings({"lr": 1e-3}, now, defaults={"rule": "paper"})
        []
    """
    saved = {**(defaults or {}), **saved}
    keys = (set(saved) | set(now)) - set(mutable)
    return sorted(k for k in keys if saved.get(k) != now.get(k))


def refuse_mixed_resume(
    directory: str | Path, changed: list[str], what: str = "run", fix: str = "another --out"
) -> None:
    """Raise :class:`MixedResumeError` naming ``directory`` and ``changed``, if any.

    Args:
        what: the kind of work ("run", "fit", "collection").
        fix: how to keep both (the output flag of the command).
    """
    if changed:
        raise MixedResumeError(
            f"{directory} holds a {what} with other settings ({', '.join(changed)}); "
            f"resuming would mix them. Use {fix}, or delete {directory} to start it over."
        )


LOCK_FILE = ".lock"


def lock_work_dir(directory: Path, doing: str) -> int:
    """Hold ``directory``'s lock (an open descriptor; closing it releases the lock) while
    one process works in it; ``doing`` says what, for the message ("trained").

    Why: two processes in one run folder or collect work dir interleave their CSV rows
    and snapshots (a command started twice, or a stopped executor whose workers still run).

    Raises:
        UserError: another process holds it.
    """
    directory.mkdir(parents=True, exist_ok=True)
    fd = os.open(directory / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise UserError(
            f"{directory} is being {doing} by another process; wait for it to finish or "
            "stop it (then rerun this command to resume)"
        ) from None
    return fd
