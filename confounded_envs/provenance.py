"""Which library versions made a file: checkpoints, datasets and run folders record them.

One owner for the list and the lookup, so a checkpoint's JSON, a Minari dataset's
``requirements`` and a run's ``config.json`` name the same packages the same way.

    >>> from confounded_envs.provenance import library_versions
    >>> sorted(library_versions(("numpy", "gymnasium")))
    ['gymnasium', 'numpy']
"""

from __future__ import annotations

import os
import platform
import subprocess
from collections.abc import Iterable
from functools import cache
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

__all__ = [
    "FIT_LIBRARIES",
    "library_versions",
    "version_changes",
    "version_pins",
    "requirements",
    "source_revision",
    "cpu_model",
    "machine",
]

# What decides a potential's numbers: the simulator, the env API, the arrays, the nets.
FIT_LIBRARIES = ("confounded-envs", "gymnasium", "mujoco", "numpy", "torch")


def library_versions(names: Iterable[str] = FIT_LIBRARIES) -> dict[str, str]:
    """``{distribution: version}`` of the installed ones (a missing one is left out)."""
    out = {}
    for name in names:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            continue
    return out


def version_changes(saved: dict[str, str], now: dict[str, str]) -> list[str]:
    """The libraries whose version differs between ``saved`` and ``now`` (``"mujoco
    4.1.0 then, 4.2.0 now"``), our own package and the git commit left out: they change
    with every session's code, and what they change is checked by the settings.

    >>> version_changes({"mujoco": "4.1.0", "git": "a"}, {"mujoco": "4.2.0", "git": "b"})
    ['mujoco 4.1.0 then, 4.2.0 now']
    """
    own = {"confounded-envs", "git"}
    names = sorted((saved.keys() | now.keys()) - own)
    return [
        f"{n} {saved.get(n, 'absent')} then, {now.get(n, 'absent')} now"
        for n in names
        if saved.get(n) != now.get(n)
    ]


def version_pins(saved: dict[str, str], now: dict[str, str]) -> str:
    """The ``pip install`` arguments that bring ``now`` back to ``saved`` where both name a
    library and disagree (``"mujoco==4.1.0"``); empty when there is nothing to pin.

    >>> version_pins({"mujoco": "4.1.0", "numpy": "2.0"}, {"mujoco": "4.2.0", "numpy": "2.0"})
    'mujoco==4.1.0'
    """
    return " ".join(f"{n}=={saved[n]}" for n in sorted(saved) if n in now and saved[n] != now[n])


def mixed_versions(
    directory: Path, saved: dict[str, str], now: dict[str, str], what: str, record: Path
) -> str | None:
    """The one-line refusal to resume the ``what`` (a run, a fit) in ``directory`` under
    other library versions than ``saved`` (half its numbers from each would be neither's),
    naming the pins that bring them back, or None when they agree."""
    changed = version_changes(saved, now)
    if not changed:
        return None
    pins = version_pins(saved, now)
    return (
        f"{directory} holds a {what} made with other library versions ({', '.join(changed)}); "
        f"resuming would mix them. Install the {what}'s: "
        + (f"pip install {pins}" if pins else f"the versions in {record}")
    )


def requirements(names: Iterable[str] = ("gymnasium", "mujoco")) -> list[str]:
    """Pinned requirement strings (``"mujoco==3.3.0"``), as Minari's ``requirements``."""
    return [f"{k}=={v}" for k, v in library_versions(names).items()]


@cache
def source_revision() -> str | None:
    """The git commit of the source tree this package runs from, or None (installed
    from a wheel, or no git): a permalink to the code where no public URL exists."""
    root = Path(__file__).resolve().parent.parent
    if not (root / ".git").exists():
        return None
    try:
        out = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True, text=True, timeout=10, check=True,
        )  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    dirty = subprocess.run(
        ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
        capture_output=True, text=True, timeout=10,
    ).stdout.strip()  # fmt: skip
    return out.stdout.strip() + ("-dirty" if dirty else "")


@cache
def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else what :mod:`platform` knows.

    Timings are only comparable on the same CPU, so every timing this project records
    names it, from this one function.
    """
    info = Path("/proc/cpuinfo")
    try:
        lines = info.read_text().splitlines() if info.is_file() else []
    except OSError:
        lines = []
    for line in lines:
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def machine() -> str:
    """One line for a timing's record: ``"AMD EPYC (x86_64, 2 CPUs)"``."""
    return f"{cpu_model()} ({platform.machine()}, {os.cpu_count()} CPUs)"
