"""Refuse to add runs to an experiment under other library versions than its own.

    python benchmarks/check_run_versions.py docs/results/runs

A new machine's ``pip install`` may pick a newer mujoco (it did: 4.2.0 where the evidence
run's first seeds used 4.1.0). The runner refuses to *continue* a run under other
versions; this refuses to *start* the experiment's next seeds under them, so that every
seed of one comparison ran on one simulator. It reads the ``versions`` of every
``config.json`` below the folder (they must agree among themselves), compares them with
the installed ones, and on a difference prints the ``pip install`` that restores them and
exits 1. Our own package and the git commit are left out (see ``version_changes``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from confounded_envs.benchmark.runner import versions
from confounded_envs.provenance import version_changes, version_pins


def recorded_versions(root: Path) -> dict[str, str] | None:
    """The versions the runs below ``root`` share (None when there are none); raises
    ``ValueError`` naming two runs that disagree."""
    first: tuple[Path, dict[str, str]] | None = None
    for config in sorted(root.glob("*/*/seed*/config.json")):
        got = json.loads(config.read_text()).get("versions", {})
        if first is None:
            first = (config, got)
        elif changes := version_changes(first[1], got):
            raise ValueError(f"{first[0]} and {config} disagree: {', '.join(changes)}")
    return None if first is None else first[1]


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    try:
        saved = recorded_versions(Path(argv[0]))
    except ValueError as e:
        print(f"check_run_versions: {e}", file=sys.stderr)
        return 1
    if saved is None:
        print(f"check_run_versions: no runs below {argv[0]}: nothing to match")
        return 0
    now = versions()
    if changes := version_changes(saved, now):
        pins = version_pins(saved, now)
        print(
            f"check_run_versions: the runs below {argv[0]} used other versions "
            f"({', '.join(changes)}); first: pip install {pins}",
            file=sys.stderr,
        )
        return 1
    print(f"check_run_versions: installed versions match the runs below {argv[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
