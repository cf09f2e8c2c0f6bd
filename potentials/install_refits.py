"""Install the refits that win into the package, never under a run that depends on the old one.

    python -m potentials.install_refits DIR [--data auto|minari|sample] [--runs ROOT]...
        [--replace-used] [--dry-run] [--out FILE]

``DIR`` holds refits as ``potentials.fit --out DIR`` writes them. Each is judged against
the packaged checkpoint of its (env ID, method) by issue 21's rule
(:mod:`potentials.replacement`); a winner is copied to
``confounded_envs/pretrained/<env_id>/<method>.{safetensors,json}``, the package
registry's ``checkpoints:`` section is rewritten with the new hashes and
``docs/checkpoints.md`` is regenerated.

A result must stay reproducible from the potential it was trained with, so a winner
whose incumbent is the potential of a benchmark run (its ``config.json`` records
``applied.potential_sha256``; the ``constant`` arm records the causal potential it took
``c`` from) is **kept out**:

- while any such run is unfinished, always: its resume would refuse the new file, and
  its arm would mix two potentials;
- when all of them have finished, unless ``--replace-used`` is given. Their committed
  ``config.json`` keeps the old sha256, and the old file stays in git history.

Runs are looked for under ``~/.cache/confounded-envs`` and the checkout's
``docs/results`` (finished runs' committed logs), plus every ``--runs ROOT``.
``--dry-run`` prints what would happen and writes nothing.

Example:
    >>> used = RunUse(Path("r/seed0"), finished=False)
    >>> blocked_by([used], replace_used=True)
    'the potential of 1 unfinished run (r/seed0): a run must end on the potential it began with'
"""

from __future__ import annotations

import json
import shutil
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import yaml

from confounded_envs.argparsing import OneLineErrorParser
from confounded_envs.checkpoints import checkpoint_paths, load_checkpoint, sha256_file
from confounded_envs.errors import run_cli
from confounded_envs.registry import CONSTANT_SOURCE, PACKAGE_DIR, package_registry
from potentials.replacement import Choice, add_judging_args, choose, emit, table

__all__ = [
    "PRETRAINED",
    "RunUse",
    "runs_using",
    "blocked_by",
    "write_package_registry",
    "install",
    "main",
]

PROG = "python -m potentials.install_refits"
ROOT = PACKAGE_DIR.parent
PRETRAINED = PACKAGE_DIR / "pretrained"
REGISTRY = ROOT / "registry.yaml"
DEFAULT_RUN_ROOTS = (Path("~/.cache/confounded-envs").expanduser(), ROOT / "docs" / "results")


@dataclass(frozen=True)
class RunUse:
    """A benchmark run whose potential is a given checkpoint."""

    run: Path
    finished: bool


def _applied_sha(config: Path) -> str | None:
    try:
        data = json.loads(config.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None  # not a run's config (a fit's, a damaged file): not ours to judge
    applied = data.get("applied") if isinstance(data, dict) else None
    return applied.get("potential_sha256") if isinstance(applied, dict) else None


def runs_using(sha256: str, roots: Iterable[Path]) -> list[RunUse]:
    """The run folders under ``roots`` (those with an ``eval.csv``) trained on ``sha256``.

    A run is finished when its ``done.json`` exists, or when it lies under the checkout's
    ``docs/`` (only finished runs' logs are committed).
    """
    docs = (ROOT / "docs").resolve()
    found: dict[Path, RunUse] = {}
    for root in roots:
        if not root.is_dir():
            continue
        for config in root.rglob("config.json"):
            run = config.parent
            if not (run / "eval.csv").is_file() or _applied_sha(config) != sha256:
                continue
            real = run.resolve()
            done = (run / "done.json").is_file() or real.is_relative_to(docs)
            found[real] = RunUse(run, done)
    return sorted(found.values(), key=lambda u: str(u.run))


def blocked_by(uses: Sequence[RunUse], replace_used: bool) -> str | None:
    """Why the incumbent must stay (None: it may be replaced)."""
    open_ = [u for u in uses if not u.finished]
    if open_:
        return (
            f"the potential of {len(open_)} unfinished run{'s' * (len(open_) > 1)} "
            f"({open_[0].run}): a run must end on the potential it began with"
        )
    if uses and not replace_used:
        return (
            f"the potential of {len(uses)} finished run{'s' * (len(uses) > 1)} ({uses[0].run}); "
            "pass --replace-used once their results are committed"
        )
    return None


def write_package_registry(pretrained: Path = PRETRAINED, registry: Path = REGISTRY) -> dict:
    """Replace ``registry``'s ``checkpoints:`` section (the file's last) with what is in
    ``pretrained``: paths relative to its parent (the package), sha256 of both files.
    The head of the file (tasks, comments) stays as it is."""
    entries: dict = {}
    for weights in sorted(pretrained.glob("*/*.safetensors")):
        env_id, method = weights.parent.name, weights.stem
        entries.setdefault(env_id, {})[method] = {
            "path": str(weights.relative_to(pretrained.parent)),
            "sha256": sha256_file(weights),
            "metadata_sha256": sha256_file(weights.with_suffix(".json")),
        }
    text = registry.read_text()
    head = text[: text.index("\ncheckpoints:")]
    body = (
        yaml.safe_dump({"checkpoints": entries}, sort_keys=True) if entries else "checkpoints: {}\n"
    )
    registry.write_text(head + "\n" + body)
    return entries


def _copy_in(choice: Choice, pretrained: Path) -> Path:
    """Copy the refit's two files over the packaged ones (weights last: a kill between
    the two leaves hashes that fail to load, never a silently mixed checkpoint)."""
    weights, meta = checkpoint_paths(choice.refit)
    dest = pretrained / choice.env_id / f"{choice.method}.safetensors"
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy2(meta, dest.with_suffix(".json"))
    shutil.copy2(weights, dest)
    if choice.method == CONSTANT_SOURCE and load_checkpoint(dest).metadata.phi_mean is None:
        from potentials.phi_mean import add_phi_mean  # a fit made before the samples existed

        add_phi_mean(dest)
    return dest


def install(
    choices: Sequence[Choice],
    run_roots: Sequence[Path],
    replace_used: bool = False,
    dry_run: bool = False,
    pretrained: Path = PRETRAINED,
) -> list[str]:
    """Install the winners of ``choices`` that no run depends on; one line per winner."""
    reg = package_registry()
    lines = []
    for c in (c for c in choices if c.replace):
        entry = reg.checkpoints.get((c.env_id, c.method))
        uses = runs_using(entry.sha256, run_roots) if entry and entry.sha256 else []
        why = blocked_by(uses, replace_used)
        if why is not None:
            lines.append(f"kept {c.env_id} {c.method}: the packaged one is {why}")
            continue
        if not dry_run:
            _copy_in(c, pretrained)
        lines.append(f"{'would install' if dry_run else 'installed'} {c.env_id} {c.method}")
    return lines


def build_parser() -> OneLineErrorParser:
    p = OneLineErrorParser(prog=PROG, description=__doc__.splitlines()[0])
    add_judging_args(p)  # --out: the table and the outcome
    p.add_argument("--runs", type=Path, action="append", default=[], help="also look for runs here")
    p.add_argument(
        "--replace-used",
        action="store_true",
        help="replace a potential that finished runs used (never one of an unfinished run)",
    )
    p.add_argument("--dry-run", action="store_true", help="say what would happen, write nothing")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    def run() -> int:
        choices = choose(args.refits, package_registry().checkpoints, args.data, args.max_states)
        lines = install(
            choices,
            [*DEFAULT_RUN_ROOTS, *(r.expanduser() for r in args.runs)],
            replace_used=args.replace_used,
            dry_run=args.dry_run,
        )
        if any(line.startswith("installed") for line in lines):
            from potentials import checkpoint_report

            write_package_registry()
            package_registry.cache_clear()
            checkpoint_report.write_doc()
        outcome = "\n".join(f"- {line}" for line in lines or ["no winner"])
        return emit(table(choices) + "\n\n" + outcome, args.out)

    return run_cli(run, PROG)


if __name__ == "__main__":
    sys.exit(main())
