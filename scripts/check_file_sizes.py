"""Refuse tracked (or staged) files over 2 MB outside confounded_envs/pretrained/.

Why: a submission over its size limit is refused whole. Run folders, replay buffers,
snapshots, model zips and datasets belong under ~/.cache/confounded-envs/ or
~/.minari/datasets, never in git. .ci/run and the pre-commit hook call this.

    python scripts/check_file_sizes.py [--max-mb 2] [FILE ...]   (default: git ls-files)
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

ALLOWED = ("confounded_envs/pretrained/",)


def too_large(paths: list[str], max_bytes: int) -> list[tuple[str, int]]:
    """The paths (outside :data:`ALLOWED`) whose files exceed ``max_bytes``."""
    out = []
    for p in paths:
        path = Path(p)
        if p.startswith(ALLOWED) or not path.is_file():
            continue
        size = path.stat().st_size
        if size > max_bytes:
            out.append((p, size))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", help="files to check (default: all tracked)")
    parser.add_argument("--max-mb", type=float, default=2.0)
    args = parser.parse_args(argv)
    files = (
        args.files
        or subprocess.run(
            ["git", "ls-files"], capture_output=True, text=True, check=True
        ).stdout.split()
    )
    bad = too_large(files, int(args.max_mb * 1024 * 1024))
    for p, size in bad:
        print(
            f"{p}: {size / 2**20:.1f} MB, over {args.max_mb:g} MB; keep run folders, "
            "buffers, snapshots and datasets out of git (~/.cache/confounded-envs/)",
            file=sys.stderr,
        )
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
