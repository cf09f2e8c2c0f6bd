"""Copy the small logs of finished runs (eval.csv, train.csv, config.json) into the repo.

    python benchmarks/copy_finished_logs.py ROOT DEST

For every ``<env>/<method>/seed<k>`` below ROOT whose ``done.json`` exists, the three
files go to the same place below DEST; snapshots, buffers and models never do (commit
only small results). Prints what it copied and what is not finished yet.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

FILES = ("eval.csv", "train.csv", "config.json")


def copy_finished(root: Path, dest: Path) -> tuple[list[Path], list[Path]]:
    """The run folders copied and the unfinished ones left, relative to ``root``."""
    copied, left = [], []
    for run in sorted(p.parent for p in root.glob("*/*/seed*/eval.csv")):
        rel = run.relative_to(root)
        if not (run / "done.json").is_file():
            left.append(rel)
            continue
        (dest / rel).mkdir(parents=True, exist_ok=True)
        for name in FILES:
            if (run / name).is_file():
                shutil.copy2(run / name, dest / rel / name)
        copied.append(rel)
    return copied, left


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    copied, left = copy_finished(Path(argv[0]).expanduser(), Path(argv[1]))
    for rel in copied:
        print(f"copied   {rel}")
    for rel in left:
        print(f"unfinished {rel}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
