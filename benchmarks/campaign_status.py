"""Where the CPU campaign (benchmarks/campaign.sh) stands: one look at its state on disk.

    python benchmarks/campaign_status.py [--cache ~/.cache/confounded-envs] [--runs]

Prints the phases done (their markers), then for each results tree the benchmark runs
by env and arm: how many are finished, how far the others are (the last snapshot's step,
which is where a resume starts), and the seed-steps left against the plan's; then the
collect work dirs (levels reached, steps) and the fits under the refits root. Reads
files only; it starts and stops nothing. ``--runs`` lists every run.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from datetime import datetime, timezone
from pathlib import Path

PHASES = (
    "evidence_stage1",
    "evidence_verdict",
    "evidence_stage2",
    "evidence_final_verdict",
    "remake_datasets",
    "refits",
    "refs_and_recurrent",
)
TREES = {"hopper_mask2": 300_000, "refs": 300_000}  # results trees and their budgets
REPO = Path(__file__).resolve().parents[1]
PLANS = {"hopper_mask2": REPO / "docs" / "results" / "plan_hopper_mask2.yaml"}
SEED_STEPS_PER_S = 89  # both cores, the evidence run's live rate at N = 1 (docs/performance.md)


def _read(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def snapshot_state(run: Path) -> tuple[Path, dict] | None:
    """The readable state file a resume of ``run`` starts from (``snapshot.old``'s while
    a swap was cut short) and its contents, or None."""
    for name in ("snapshot", "snapshot.old"):
        state = _read(run / name / "state.json")
        if state is not None:
            return run / name / "state.json", state
    return None


def run_step(run: Path) -> tuple[int, bool]:
    """(steps a resume starts from, finished?) of one run folder: its ``done.json``, else
    its snapshot (``snapshot.old`` while a swap was cut short, as the runner reads it)."""
    done = _read(run / "done.json")
    if done is not None:
        return int(done["timesteps"]), True
    snap = snapshot_state(run)
    return (int(snap[1]["timesteps"]), False) if snap is not None else (0, False)


def run_budget(run: Path, default: int) -> int:
    """The run's own step budget (``total_steps`` in its config.json), else ``default``."""
    cfg = _read(run / "config.json") or {}
    return int(cfg.get("total_steps") or default)


def _mtime(path: Path) -> float:
    return path.stat().st_mtime


def _when(path: Path) -> str:
    t = datetime.fromtimestamp(path.stat().st_mtime, timezone.utc)
    return t.strftime("%m-%d %H:%M UTC")


def tree_lines(root: Path, budget: int, every: bool) -> list[str]:
    """A line per (env, arm) of a results tree, and its total."""
    arms: dict[tuple[str, str], list[tuple[int, int, bool, Path]]] = defaultdict(list)
    for cfg in sorted(root.glob("*/*/seed*/config.json")):
        run = cfg.parent
        step, done = run_step(run)
        arms[(run.parent.parent.name, run.parent.name)].append((int(run.name[4:]), step, done, run))
    lines, left = [f"{root}:"], 0
    for (env, arm), runs in sorted(arms.items()):
        n_done = sum(d for _, _, d, _ in runs)
        steps = [s for _, s, d, _ in runs if not d]
        left += sum(run_budget(r, budget) - s for _, s, d, r in runs if not d)
        # When the newest snapshot was written: a session stopping just after one loses
        # least (the runs resume from their snapshots).
        snaps = [f[0] for _, _, d, r in runs if not d and (f := snapshot_state(r)) is not None]
        newest = f" (newest snapshot {_when(max(snaps, key=_mtime))})" if snaps else ""
        span = f", the others at {min(steps):,}-{max(steps):,}{newest}" if steps else ""
        lines.append(f"  {env} {arm}: {n_done}/{len(runs)} finished{span}")
        if every:
            for seed, step, done, run in sorted(runs):
                snap = run / ("done.json" if done else "snapshot/state.json")
                stamp = _when(snap) if snap.exists() else "no snapshot"
                lines.append(f"    seed {seed}: {step:,}{' done' if done else ''} ({stamp})")
    lines.append(f"  seed-steps left in the runs started: {left:,}")
    return lines


def plan_lines(root: Path, plan_path: Path) -> list[str]:
    """Each stage of a plan: its runs finished, and its seed-steps left (unstarted included)."""
    import yaml

    plan = yaml.safe_load(plan_path.read_text())
    budget, env = int(plan["budget_steps"]), plan["env"]
    base = env.split("Confounded", 1)[-1].rsplit("-mask", 1)[0]  # full runs live under it
    lines = []
    for k, stage in enumerate(plan["design"]["stages"], 1):
        done = left = total = 0
        for arm, seeds in stage.items():
            for seed in range(int(seeds)):
                run = root / (base if arm == "full" else env) / arm / f"seed{seed}"
                step, finished = run_step(run) if run.is_dir() else (0, False)
                done, total = done + finished, total + 1
                left += 0 if finished else budget - step
        hours = left / SEED_STEPS_PER_S / 3600
        lines.append(
            f"  plan stage {k} (seeds from 0): {done}/{total} runs finished, "
            f"{left:,} seed-steps left (about {hours:.0f} h of both cores at "
            f"{SEED_STEPS_PER_S} seed-steps/s)"
        )
    return lines


def collect_lines(root: Path) -> list[str]:
    lines = [f"{root}:"]
    for state_path in sorted(root.glob("*/state.json")):
        state = _read(state_path) or {}
        reached = ", ".join(
            f"{lv} at {r['timesteps']:,}" for lv, r in state.get("reached", {}).items()
        )
        lines.append(
            f"  {state_path.parent.name}: {state.get('timesteps', 0):,} steps"
            f"{'; reached ' + reached if reached else ''}"
        )
    return lines


def fit_lines(root: Path) -> list[str]:
    lines = [f"{root}:"]
    for ckpt in sorted(root.glob("**/*.safetensors")):
        lines.append(f"  {ckpt.relative_to(root)} ({_when(ckpt)})")
    return lines


def log_lines(log: Path, last: int = 4) -> list[str]:
    """The driver's last ``[campaign]`` lines (what started, finished or FAILED last)."""
    if not log.is_file():
        return []
    with log.open(errors="replace") as f:
        mine = [line.rstrip() for line in f if line.startswith("[campaign]")]
    return [f"{log}, last lines:"] + [f"  {line}" for line in mine[-last:]]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cache", type=Path, default=Path.home() / ".cache" / "confounded-envs")
    p.add_argument("--runs", action="store_true", help="list every run")
    args = p.parse_args(argv)
    marks = args.cache / "campaign"
    out = [
        "phases: " + ", ".join(f"{ph} {'done' if (marks / ph).exists() else '-'}" for ph in PHASES)
    ]
    for name, budget in TREES.items():
        if (args.cache / name).is_dir():
            out += tree_lines(args.cache / name, budget, args.runs)
            if name in PLANS:
                out += plan_lines(args.cache / name, PLANS[name])
    if (args.cache / "collect").is_dir():
        out += collect_lines(args.cache / "collect")
    if (args.cache / "refits").is_dir():
        out += fit_lines(args.cache / "refits")
    out += log_lines(args.cache / "campaign.log")
    print("\n".join(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
