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
``applied.potential_sha256`` from the run's start; the ``constant`` arm records the
causal potential it took ``c`` from) is **kept out**:

- while any such run is unfinished, always: its resume would refuse the new file, and
  its arm would mix two potentials;
- while a pre-registered plan (``docs/results/plan_*.yaml``) on that env has an arm that
  loads it (``causal``, ``constant`` and ``causal-invariant`` load the causal one) and
  planned runs that are not finished, since a later stage may still start them; unless
  ``--plan-ended NAME`` says that plan's verdict is final (it stopped at a look);
- when all of them have finished, unless ``--replace-used`` is given. Their committed
  ``config.json`` keeps the old sha256, and the old file stays in git history.

Runs are looked for under ``~/.cache/confounded-envs``, the checkout's ``runs/`` (the
benchmark's default ``--out``) and ``docs/results`` (finished runs' committed logs), plus
every ``--runs ROOT``. ``--dry-run`` prints what would happen and changes nothing in the
package (``--out`` is still written).

Example:
    >>> used = RunUse(Path("r/seed0"), finished=False)
    >>> blocked_by([used], replace_used=True)
    'the potential of 1 unfinished run (r/seed0): a run must end on the potential it began with'
"""

from __future__ import annotations

import csv
import json
import shutil
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import yaml

from confounded_envs.argparsing import OneLineErrorParser
from confounded_envs.checkpoints import checkpoint_paths, load_checkpoint, sha256_file
from confounded_envs.errors import UserError, run_cli
from confounded_envs.registry import CONSTANT_SOURCE, PACKAGE_DIR, package_registry
from potentials.replacement import Choice, add_judging_args, choose, emit, table

if TYPE_CHECKING:
    from confounded_envs.benchmark.prereg import Plan

__all__ = [
    "PRETRAINED",
    "RunUse",
    "runs_using",
    "arms_loading",
    "plans_open",
    "blocked_by",
    "write_package_registry",
    "install",
    "main",
]

PROG = "python -m potentials.install_refits"
ROOT = PACKAGE_DIR.parent
PRETRAINED = PACKAGE_DIR / "pretrained"
REGISTRY = ROOT / "registry.yaml"
PLANS = ROOT / "docs" / "results"
DEFAULT_RUN_ROOTS = (Path("~/.cache/confounded-envs").expanduser(), ROOT / "runs", PLANS)


@dataclass(frozen=True)
class RunUse:
    """A benchmark run whose potential is a given checkpoint."""

    run: Path
    finished: bool


def _config(run: Path) -> dict:
    """``run``'s ``config.json``; empty when unreadable (a damaged file: not ours to judge)."""
    try:
        data = json.loads((run / "config.json").read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return {}
    return data if isinstance(data, dict) else {}


def _applied_sha(run: Path) -> str | None:
    applied = _config(run).get("applied")  # a fit's config has none
    return applied.get("potential_sha256") if isinstance(applied, dict) else None


def runs_using(sha256: str, roots: Iterable[Path]) -> list[RunUse]:
    """The run folders under ``roots`` trained on ``sha256``: every ``config.json`` that
    records it (the runner writes it before the first step, so a run killed before its
    first evaluation counts too). Finished: see :func:`_finished`.
    """
    found: dict[Path, RunUse] = {}
    for root in roots:
        if not root.is_dir():
            continue
        for config in root.rglob("config.json"):
            run = config.parent
            if _applied_sha(run) == sha256:
                found[run.resolve()] = RunUse(run, _finished(run))
    return sorted(found.values(), key=lambda u: str(u.run))


def _finished(run: Path) -> bool:
    """Its ``done.json`` exists, or it lies under the checkout's ``docs/`` (only finished
    runs' logs are committed)."""
    return (run / "done.json").is_file() or run.resolve().is_relative_to((ROOT / "docs").resolve())


def arms_loading(method: str) -> set[str]:
    """The benchmark arms whose training env loads the checkpoint of ``method``."""
    from confounded_envs.benchmark.config import ARMS, shaping_of

    def loads(arm: str) -> bool:
        shaping = shaping_of(arm)
        return shaping == method or (shaping == "constant" and method == CONSTANT_SOURCE)

    return {arm for arm in ARMS if loads(arm)}


def _steps_done(run: Path) -> int:
    """How far a finished run went: its ``done.json``'s timesteps, else (committed logs)
    its last evaluation's; 0 when neither is readable (a damaged marker reads as
    unfinished, so it keeps the potential out rather than letting it go)."""
    from confounded_envs.benchmark.results import read_done

    try:
        done = read_done(run)
        if done is not None:
            return int(done["timesteps"])
        with (run / "eval.csv").open() as f:
            rows = list(csv.DictReader(f))
        return int(float(rows[-1]["timesteps"])) if rows else 0
    except (OSError, KeyError, ValueError, TypeError, UserError):
        return 0


def _finished_runs(roots: Iterable[Path], plan: Plan) -> dict[tuple[str, str, int], int]:
    """(env, arm, seed) -> the most steps of a finished ``<env>/<arm>/seed<k>`` folder
    under ``roots`` that evaluated as ``plan`` does (its cadence and episodes, as
    ``summarize --plan`` requires): a plan's run is one that reached the plan's budget.
    A pilot's run of the same seed, evaluated otherwise or at a smaller budget, is not;
    a longer run is, as ``summarize --plan`` caps its evaluations at the budget."""
    wanted = plan.eval_settings
    out: dict[tuple[str, str, int], int] = {}
    for root in roots:
        if not root.is_dir():
            continue
        for run in root.rglob("seed*"):
            if not (run.is_dir() and run.name[4:].isdigit() and _finished(run)):
                continue
            config = _config(run)
            if any(config.get(k) != v for k, v in wanted.items()):
                continue
            key = (run.parent.parent.name, run.parent.name, int(run.name[4:]))
            out[key] = max(out.get(key, 0), _steps_done(run))
    return out


def plans_open(
    env_id: str,
    method: str,
    roots: Sequence[Path],
    plans: Path = PLANS,
    ended: Iterable[str] = (),
) -> list[str]:
    """Why a pre-registered plan still needs the packaged ``(env_id, method)``: one line
    per plan on ``env_id`` with an arm loading it and planned runs not all finished."""
    from confounded_envs.benchmark.envs import base_id_of
    from confounded_envs.benchmark.prereg import load_plan

    lines = []
    for path in sorted(plans.glob("plan_*.yaml")):
        try:
            plan = load_plan(path)
        except UserError:
            continue  # not a summarize plan (the learning check's has a reader of its own)
        arms = sorted(arms_loading(method) & set(plan.arms))
        if plan.env != env_id or plan.name in set(ended) or not arms:
            continue
        done = _finished_runs(roots, plan)
        left = [
            (arm, seed)
            for arm in arms
            for seed in plan.arms[arm]
            if done.get((base_id_of(env_id) if arm == "full" else env_id, arm, seed), 0)
            < plan.budget_steps
        ]
        if left:
            lines.append(
                f"used by plan {plan.name} ({path.name}): {len(left)} of its planned "
                f"{', '.join(arms)} runs are not finished (a later stage may still start "
                f"them); pass --plan-ended {plan.name} once its verdict is final"
            )
    return lines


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
    registry: Path = REGISTRY,
    plans: Path = PLANS,
    plans_ended: Iterable[str] = (),
) -> list[str]:
    """Install the winners of ``choices`` that nothing depends on; one line per winner.

    The registry's ``checkpoints:`` section is rewritten from ``pretrained`` after the
    copies, also when one of them fails midway, so that the files and their hashes agree.
    """
    reg = package_registry()
    lines: list[str] = []
    try:
        for c in (c for c in choices if c.replace):
            entry = reg.checkpoints.get((c.env_id, c.method))
            uses = runs_using(entry.sha256, run_roots) if entry and entry.sha256 else []
            why = blocked_by(uses, replace_used)
            if why is not None:
                lines.append(f"kept {c.env_id} {c.method}: the packaged one is {why}")
                continue
            if entry is not None and (
                held := plans_open(c.env_id, c.method, run_roots, plans, plans_ended)
            ):
                lines.append(f"kept {c.env_id} {c.method}: the packaged one is {held[0]}")
                continue
            if not dry_run:
                _copy_in(c, pretrained)
            lines.append(f"{'would install' if dry_run else 'installed'} {c.env_id} {c.method}")
    finally:
        if any(line.startswith("installed") for line in lines):
            write_package_registry(pretrained, registry)
            package_registry.cache_clear()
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
    p.add_argument(
        "--plan-ended",
        action="append",
        default=[],
        metavar="NAME",
        help="a pre-registered plan whose verdict is final (it stopped at a look)",
    )
    p.add_argument(
        "--dry-run", action="store_true", help="say what would happen; the package is unchanged"
    )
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
            plans_ended=args.plan_ended,
        )
        if any(line.startswith("installed") for line in lines):
            from potentials import checkpoint_report

            if checkpoint_report.write_doc():
                raise UserError(
                    "installed, but docs/checkpoints.md could not be regenerated (above); run "
                    f"{checkpoint_report.DOC_COMMAND}"
                )
        outcome = "\n".join(f"- {line}" for line in lines or ["no winner"])
        return emit(table(choices) + "\n\n" + outcome, args.out)

    return run_cli(run, PROG)


if __name__ == "__main__":
    sys.exit(main())
