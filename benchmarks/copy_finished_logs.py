"""Copy the small logs of finished runs (eval.csv, train.csv, config.json) into the repo,
or put them back into a run root that a new machine lost.

    python benchmarks/copy_finished_logs.py ROOT DEST
    python benchmarks/copy_finished_logs.py --restore DEST ROOT

For every ``<env>/<method>/seed<k>`` below ROOT whose ``done.json`` exists, the three
files go to the same place below DEST; snapshots, buffers and models never do (commit
only small results). Prints what it copied and what is not finished yet.

``--restore`` goes the other way, for a machine handed back without its cache: every
committed run whose ``eval.csv`` reaches its ``config.json``'s ``total_steps`` is copied
back below ROOT with a ``done.json`` that says where it came from, so that rerunning the
campaign skips it instead of running it again. A run folder ROOT already has is left
alone (its own state wins).
"""

from __future__ import annotations

import json
import shutil
import sys
from datetime import datetime, timezone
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


def _last_step(eval_csv: Path) -> int:
    """The timesteps of the last whole row of a run's eval.csv (0 when it has none)."""
    rows = [r for r in eval_csv.read_text().splitlines()[1:] if r.strip()]
    return int(rows[-1].split(",", 1)[0]) if rows else 0


def restore_finished(dest: Path, root: Path) -> tuple[list[Path], list[Path]]:
    """Committed finished runs below ``dest`` copied back below ``root`` (with a done
    marker), and those skipped (unfinished in the repo, or already below ``root``)."""
    restored, skipped = [], []
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    for run in sorted(p.parent for p in dest.glob("*/*/seed*/eval.csv")):
        rel = run.relative_to(dest)
        total = json.loads((run / "config.json").read_text())["total_steps"]
        if _last_step(run / "eval.csv") < total or (root / rel).exists():
            skipped.append(rel)
            continue
        (root / rel).mkdir(parents=True)
        for name in FILES:
            shutil.copy2(run / name, root / rel / name)
        done = {"timesteps": int(total), "restored_from": str(run), "restored_at": stamp}
        (root / rel / "done.json").write_text(json.dumps(done, indent=2))
        restored.append(rel)
    return restored, skipped


def main(argv: list[str]) -> int:
    restore = argv[:1] == ["--restore"]
    args = argv[1:] if restore else argv
    if len(args) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    src, dst = Path(args[0]).expanduser(), Path(args[1]).expanduser()
    if restore:
        for rel in restore_finished(src, dst)[0]:
            print(f"restored {rel}")
        return 0
    copied, left = copy_finished(src, dst)
    for rel in copied:
        print(f"copied   {rel}")
    for rel in left:
        print(f"unfinished {rel}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
