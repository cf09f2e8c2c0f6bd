"""``python -m confounded_envs.benchmark {run,summarize}``."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Sequence
from types import ModuleType

from confounded_envs.benchmark.config import ARMS, SACConfig, parse_list, parse_seeds

__all__ = ["main", "build_parser"]

_D = SACConfig()


def _add_run(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="train and evaluate (env, method, seed) jobs",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--env",
        action="append",
        required=True,
        help="confounded env ID(s), comma-separated or repeated",
    )
    p.add_argument(
        "--shaping",
        "--methods",
        dest="methods",
        action="append",
        help=f"methods, comma-separated, from {', '.join(ARMS)} [default: none]",
    )
    p.add_argument("--seeds", default="5", help="a count (0..N-1) or a comma list")
    p.add_argument("--steps", type=int, default=1_000_000, help="environment steps per run")
    p.add_argument("--out", default="runs/bench", help="root of the results tree")
    p.add_argument("--eval-every", type=int, default=5_000)
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument(
        "--snapshot-every",
        type=int,
        default=50_000,
        help="save model + replay buffer every this many steps (and at the end)",
    )
    p.add_argument("--executor", choices=("local", "ray"), default="local")
    p.add_argument("--workers", type=int, default=1, help="parallel jobs (local processes)")
    p.add_argument(
        "--ray-address",
        default="auto",
        help="Ray cluster address ('auto', 'ray://host:port' or 'local')",
    )
    g = p.add_argument_group("environment")
    g.add_argument("--beta", type=float, default=None, help="PBRS scale [paper's per task]")
    g.add_argument("--gamma-pbrs", type=float, default=1.0)
    g.add_argument("--frame-stack", type=int, default=4, help="k of the framestack baseline")
    g.add_argument("--max-episode-steps", type=int, default=None)
    g.add_argument("--checkpoint-dir", default=None, help="DIR/<env_id>/<method>.safetensors")
    g.add_argument("--registry", default=None, help="a user checkpoint registry file")
    s = p.add_argument_group("SAC (defaults: the paper's online hyperparameters)")
    s.add_argument("--batch-size", type=int, default=_D.batch_size)
    s.add_argument("--policy-lr", type=float, default=_D.policy_lr)
    s.add_argument("--q-lr", type=float, default=_D.q_lr)
    s.add_argument("--learning-starts", type=int, default=_D.learning_starts)
    s.add_argument("--buffer-size", type=int, default=_D.buffer_size)
    s.add_argument("--net-arch", default=",".join(map(str, _D.net_arch)))
    s.add_argument("--device", default=_D.device)
    p.add_argument(
        "--no-preflight", action="store_true", help="skip building every env once before training"
    )


def _steps(value: str) -> tuple[int, ...]:
    """``"30000,50000"`` -> ``(30000, 50000)``, for argparse."""
    try:
        steps = tuple(int(v) for v in parse_list(value))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{value!r}: give whole step counts, comma-separated, e.g. 50000,100000"
        ) from None
    if any(s <= 0 for s in steps):
        raise argparse.ArgumentTypeError(f"{value!r}: step counts must be positive")
    return steps


def _add_summarize(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "summarize",
        help="the paper's tables and plots from a results tree",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("run_dirs", nargs="+", help="results tree(s); several are merged")
    p.add_argument("--out", default=None, help="where to write [the first RUN_DIR]")
    p.add_argument("--window", type=int, default=10, help="evaluations in the smoothing window")
    p.add_argument("--baseline", default="none", help="method the scores are normalised by")
    p.add_argument("--reps", type=int, default=2000, help="bootstrap replications")
    p.add_argument("--confidence", type=float, default=0.95)
    p.add_argument("--no-ci", action="store_true", help="point estimates only (no rliable)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument(
        "--max-steps",
        type=int,
        default=None,
        help="only evaluations at or before this step (the tables of a smaller budget)",
    )
    p.add_argument(
        "--budgets",
        type=_steps,
        default=(),
        metavar="STEPS[,STEPS...]",
        help="comma-separated steps: also score the runs as they were at each "
        "(a 'Budget trend' table and budgets.csv)",
    )
    p.add_argument(
        "--ref-scores",
        default=None,
        help="JSON: env ID or base task -> {min, max}, for D4RL-normalised scores",
    )
    p.add_argument(
        "--ref-minari",
        action="append",
        default=[],
        metavar="[KEY=]DATASET_ID",
        help="read ref_min_score/ref_max_score from a local Minari dataset",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m confounded_envs.benchmark", description=__doc__
    )
    sub = parser.add_subparsers(dest="command", required=True)
    _add_run(sub)
    _add_summarize(sub)
    return parser


def _import(module: str) -> ModuleType:
    """Import a heavy part, naming the extra that provides what is missing."""
    try:
        return importlib.import_module(f"confounded_envs.benchmark.{module}")
    except ModuleNotFoundError as e:
        raise ImportError(
            f"the benchmark needs {e.name!r}: pip install 'confounded-envs[benchmark]' "
            "(on CPU machines install torch first, see README)"
        ) from e


def _cmd_run(args: argparse.Namespace) -> int:
    run_jobs = _import("executors").run_jobs
    plan = _import("plan")
    plan_jobs, preflight = plan.plan_jobs, plan.preflight

    sac = SACConfig(
        policy_lr=args.policy_lr,
        q_lr=args.q_lr,
        batch_size=args.batch_size,
        learning_starts=args.learning_starts,
        buffer_size=args.buffer_size,
        net_arch=[int(x) for x in parse_list(args.net_arch)],
        device=args.device,
    )
    jobs = plan_jobs(
        parse_list(args.env),
        parse_list(args.methods) or ["none"],
        parse_seeds(args.seeds),
        total_steps=args.steps,
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes,
        snapshot_every=args.snapshot_every,
        frame_stack=args.frame_stack,
        beta=args.beta,
        gamma_pbrs=args.gamma_pbrs,
        max_episode_steps=args.max_episode_steps,
        checkpoint_dir=args.checkpoint_dir,
        registry=args.registry,
        out=args.out,
        sac=sac,
    )
    if not args.no_preflight:
        preflight(jobs)
    results = run_jobs(jobs, args.executor, args.workers, args.ray_address)
    for r in sorted(results, key=lambda r: (r.env, r.method, r.seed)):
        extra = f" (resumed at {r.resumed_from})" if r.resumed_from is not None else ""
        print(f"{r.status:8s} {r.env}/{r.method}/seed{r.seed}: {r.timesteps} steps{extra}")
        if r.error:
            print(r.error, file=sys.stderr)
    failed = [r for r in results if r.status == "failed"]
    if failed:
        print(f"{len(failed)} of {len(results)} jobs failed", file=sys.stderr)
    return 1 if failed else 0


def _cmd_summarize(args: argparse.Namespace) -> int:
    sm = _import("summarize")
    SummaryOptions, summarize = sm.SummaryOptions, sm.summarize  # noqa: N806
    load_ref_scores, ref_scores_from_minari = sm.load_ref_scores, sm.ref_scores_from_minari

    refs = load_ref_scores(args.ref_scores) if args.ref_scores else {}
    for spec in args.ref_minari:
        refs.update(ref_scores_from_minari(spec))
    opts = SummaryOptions(
        window=args.window,
        baseline=args.baseline,
        ci=not args.no_ci,
        reps=args.reps,
        confidence=args.confidence,
        ref_scores=refs,
        max_steps=args.max_steps,
        budgets=args.budgets,
    )
    summary = summarize(args.run_dirs, args.out, opts, plots=not args.no_plots)
    print(summary.markdown)
    print("wrote " + json.dumps([str(f) for f in summary.files]), file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return {"run": _cmd_run, "summarize": _cmd_summarize}[args.command](args)
