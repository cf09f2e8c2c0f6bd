"""``python -m confounded_envs.benchmark {run,summarize}``.

A mistake in the command (a bad flag value, an unknown env or method, a damaged
``eval.csv``) is one ``error:`` line and exit status 2; Ctrl-C during ``run`` says how
to resume and exits 130 (see :func:`confounded_envs.errors.run_cli`).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import sys
import warnings
from collections.abc import Callable, Sequence
from dataclasses import replace
from types import ModuleType
from typing import Any

from confounded_envs.argparsing import (
    DefaultsHelpFormatter,
    OneLineErrorParser,
    finite_float,
    nonnegative_int,
    open_unit_interval,
    positive_float,
    positive_int,
    unit_interval,
)
from confounded_envs.benchmark.config import (
    ARMS,
    ENGINES,
    INVARIANT_ARMS,
    PRECISIONS,
    SB3_ONLY_ARMS,
    RunConfig,
    SACConfig,
    check_arm,
    parse_list,
    parse_seeds,
)
from confounded_envs.benchmark.engines import MAX_SEEDS_PER_PROCESS
from confounded_envs.errors import UserError, run_cli

# The default engine of `benchmark run`: sb3 until the learning check passes; its plan
# (docs/results/plan_learning_check.yaml, on_pass) then makes it "auto".
DEFAULT_ENGINE = "sb3"

__all__ = ["main", "build_parser"]

PROG = "python -m confounded_envs.benchmark"
DESCRIPTION = (
    "The benchmark protocol of the confounded envs: 'run' trains and evaluates SAC per "
    "(env, method, seed) and resumes stopped runs; 'summarize' writes the paper's tables "
    "and plots from a results tree."
)
_D = SACConfig()


def _type(parse: Callable[[str], Any]) -> Callable[[str], Any]:
    """An argparse type from a parser that raises UserError (one usage line, not a traceback)."""

    def convert(text: str) -> Any:
        try:
            return parse(text)
        except UserError as e:
            raise argparse.ArgumentTypeError(str(e)) from None

    return convert


def _methods(text: str) -> list[str]:
    return [check_arm(m) for m in parse_list(text)]


def _net_arch(text: str) -> list[int]:
    try:  # not parse_list: it drops empty items, and "64,,64" is more likely a typo
        sizes = [int(v) for v in text.split(",")]
    except ValueError:
        sizes = []
    if not sizes or min(sizes) <= 0:
        raise UserError(f"{text!r}: give layer widths, comma-separated, e.g. 256,256")
    return sizes


def _device(text: str) -> str:
    """A torch device string, checked by torch now rather than by SB3 in every job."""
    if text == "auto":
        return text
    import torch

    try:
        torch.device(text)
    except (RuntimeError, ValueError):
        raise UserError(
            f"{text!r} is not a torch device; use 'auto', 'cpu', 'cuda' or 'cuda:1'"
        ) from None
    return text


def _steps(value: str) -> tuple[int, ...]:
    """``"30000,50000"`` -> ``(30000, 50000)``, for argparse."""
    try:
        steps = tuple(int(v) for v in parse_list(value))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{value!r}: give whole step counts, comma-separated, e.g. 50000,100000"
        ) from None
    if not steps or any(s <= 0 for s in steps):
        raise argparse.ArgumentTypeError(f"{value!r}: step counts must be positive")
    return steps


def _add_run(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="train and evaluate (env, method, seed) jobs",
        description="Train SAC per (env, method, seed), evaluate it on the unshaped "
        "reward, snapshot it; rerunning the same command resumes stopped runs.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument(
        "--env",
        action="append",
        required=True,
        help="confounded env ID(s), comma-separated or repeated (e.g. "
        "ConfoundedHopper-v5-mask2); the base task (Hopper-v5) only with --shaping full",
    )
    p.add_argument(
        "--shaping",
        "--methods",
        dest="methods",
        action="append",
        type=_type(_methods),
        help=f"methods, comma-separated or repeated, from {', '.join(ARMS)} (default: none)",
    )
    p.add_argument(
        "--seeds",
        type=_type(parse_seeds),
        default="5",
        help="a count (5: seeds 0-4) or a comma list of seeds",
    )
    p.add_argument("--steps", type=positive_int, default=1_000_000, help="env steps per run")
    p.add_argument("--out", default="runs/bench", help="root of the results tree")
    p.add_argument(
        "--eval-every", type=positive_int, default=5_000, help="evaluate every this many steps"
    )
    p.add_argument(
        "--eval-episodes",
        type=positive_int,
        default=10,
        help="deterministic episodes per evaluation",
    )
    p.add_argument(
        "--snapshot-every",
        type=positive_int,
        default=50_000,
        help="save model + replay buffer every this many steps (and at the end)",
    )
    p.add_argument(
        "--engine",
        choices=("auto", *ENGINES),
        default=DEFAULT_ENGINE,
        help="who trains SAC: sb3 (a process a seed), batched (the seeds of an env "
        "stacked in one process), or auto: batched, and sb3 for framestack "
        "(docs/benchmark.md, Engines)",
    )
    p.add_argument(
        "--seeds-per-process",
        type=positive_int,
        default=MAX_SEEDS_PER_PROCESS,
        help="batched engine: at most this many seeds in one process",
    )
    p.add_argument(
        "--keep-buffers",
        action="store_true",
        help="keep a finished run's replay buffer (deleted by default; extending a run needs it)",
    )
    p.add_argument(
        "--tensorboard-log",
        metavar="DIR",
        help="also log to TensorBoard: one run per run folder under DIR (eval and training "
        "returns, the shaping term, SAC's losses); needs the tensorboard package",
    )
    p.add_argument("--executor", choices=("local", "ray"), default="local", help="where jobs run")
    p.add_argument(
        "--workers", type=positive_int, default=1, help="parallel jobs (local processes)"
    )
    p.add_argument(
        "--ray-address",
        default="auto",
        help="Ray cluster address ('auto', 'ray://host:port' or 'local')",
    )
    p.add_argument(
        "--no-preflight", action="store_true", help="skip building every env once before training"
    )
    g = p.add_argument_group("environment")
    g.add_argument(
        "--beta", type=finite_float, default=None, help="PBRS scale (default: the paper's per task)"
    )
    g.add_argument(
        "--gamma-pbrs",
        type=unit_interval,
        default=None,
        help="PBRS discount of the potential; refused with causal-invariant, whose discount "
        "is SAC's gamma (default: 1.0)",
    )
    g.add_argument(
        "--frame-stack", type=positive_int, default=4, help="k of the framestack baseline"
    )
    g.add_argument(
        "--max-episode-steps",
        type=positive_int,
        default=None,
        help="shorter episodes, for quick checks (default: the env's limit)",
    )
    g.add_argument(
        "--checkpoint-dir",
        default=None,
        help="potentials as DIR/<env_id>/<method>.safetensors (default: the registries)",
    )
    g.add_argument("--registry", default=None, help="a user checkpoint registry file")
    s = p.add_argument_group("SAC (defaults: the paper's online hyperparameters)")
    s.add_argument("--batch-size", type=positive_int, default=_D.batch_size, help="minibatch size")
    s.add_argument(
        "--policy-lr", type=positive_float, default=_D.policy_lr, help="actor learning rate"
    )
    s.add_argument("--q-lr", type=positive_float, default=_D.q_lr, help="critic learning rate")
    s.add_argument(
        "--learning-starts",
        type=nonnegative_int,
        default=_D.learning_starts,
        help="random warm-up steps before training (must be below --steps)",
    )
    s.add_argument(
        "--buffer-size", type=positive_int, default=_D.buffer_size, help="replay buffer size"
    )
    s.add_argument(
        "--net-arch",
        type=_type(_net_arch),
        default=",".join(map(str, _D.net_arch)),
        help="hidden layer widths of actor and critic, comma-separated",
    )
    s.add_argument(
        "--device",
        type=_type(_device),
        default=_D.device,
        help="torch device ('auto', 'cpu', 'cuda', 'cuda:1')",
    )
    s.add_argument(
        "--policy-frequency",
        type=positive_int,
        default=None,
        help="one actor update every k-th gradient step (default: 2 on batched, the "
        "paper's; sb3 supports only 1)",
    )
    s.add_argument(
        "--residual-blocks",
        type=nonnegative_int,
        default=0,
        help="batched: K residual blocks of --net-arch's width instead of the plain MLP "
        "(the paper's table lists 2)",
    )
    s.add_argument(
        "--precision",
        choices=PRECISIONS,
        default="fp32",
        help="batched: bf16 matmuls with fp32 master weights (fp32 where the CPU lacks bf16)",
    )


def _add_summarize(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "summarize",
        help="the paper's tables and plots from a results tree",
        description="Score every <env>/<method>/seed<k>/eval.csv below the results "
        "trees; write summary.md (also printed), CSVs and PNG plots.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("run_dirs", nargs="+", help="results tree(s); several are merged")
    p.add_argument("--out", default=None, help="where to write (default: the first RUN_DIR)")
    p.add_argument(
        "--window", type=positive_int, default=10, help="evaluations in the smoothing window"
    )
    p.add_argument("--baseline", default="none", help="method the scores are normalised by")
    p.add_argument("--reps", type=positive_int, default=2000, help="bootstrap replications")
    p.add_argument(
        "--confidence",
        type=open_unit_interval,
        default=0.95,
        help="confidence level of the bootstrap intervals",
    )
    p.add_argument("--no-ci", action="store_true", help="point estimates only (no rliable)")
    p.add_argument("--no-plots", action="store_true", help="tables only, no PNG plots")
    p.add_argument(
        "--max-steps",
        type=positive_int,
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
        help="JSON: env ID or base task -> {min, max}, for D4RL-normalised scores "
        "(default: registry.yaml's random-policy and full-state SAC references)",
    )
    p.add_argument(
        "--plan",
        default=None,
        metavar="FILE",
        help="a pre-registered plan (YAML, docs/benchmark.md): its comparison and verdict "
        "first, everything else labelled exploratory; runs that do not match it exit 2",
    )
    p.add_argument(
        "--ref-minari",
        action="append",
        default=[],
        metavar="[KEY=]DATASET_ID",
        help="read ref_min_score/ref_max_score from a local Minari dataset (repeatable)",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineErrorParser(prog=PROG, description=DESCRIPTION)
    sub = parser.add_subparsers(dest="command", required=True)
    _add_run(sub)
    _add_summarize(sub)
    return parser


def _import(module: str) -> ModuleType:
    """Import a heavy part, naming the extra that provides what is missing."""
    try:
        return importlib.import_module(f"confounded_envs.benchmark.{module}")
    except ModuleNotFoundError as e:
        raise UserError(
            f"the benchmark needs {e.name!r}: pip install 'confounded-envs[benchmark]' "
            "(on CPU machines install torch first, see README)"
        ) from e


def _require(module: str, message: str) -> None:
    if importlib.util.find_spec(module) is None:
        raise UserError(message)


def _check_gamma_pbrs(gamma_pbrs: float | None, methods: list[str]) -> None:
    """``--gamma-pbrs`` with an invariant arm, refused before anything is built."""
    invariant = [m for m in methods if m in INVARIANT_ARMS]
    if gamma_pbrs is not None and invariant:
        raise UserError(
            f"--gamma-pbrs {gamma_pbrs} cannot be given with method {invariant[0]}: that arm "
            f"sets gamma_pbrs to SAC's gamma ({_D.gamma}); drop --gamma-pbrs, or give it in "
            f"a command without {invariant[0]}"
        )


def _cmd_run(args: argparse.Namespace) -> int:
    executors = _import("executors")
    plan = _import("plan")
    if args.executor == "ray":
        _require("ray", executors.RAY_MISSING)
    sac = SACConfig(
        policy_lr=args.policy_lr,
        q_lr=args.q_lr,
        batch_size=args.batch_size,
        learning_starts=args.learning_starts,
        buffer_size=args.buffer_size,
        net_arch=args.net_arch,
        device=args.device,
        policy_frequency=args.policy_frequency,
        residual_blocks=args.residual_blocks,
    )
    methods = [m for group in args.methods or [["none"]] for m in group]
    _check_gamma_pbrs(args.gamma_pbrs, methods)
    jobs = []
    for engine, engine_methods in engines_for(args.engine, methods).items():
        jobs += _plan(args, engine, engine_methods, replace(sac))  # one SACConfig each
    if args.tensorboard_log:  # before any training: the package is there, the dir writable
        from confounded_envs.benchmark.tensorboard import check_log_dir

        check_log_dir(args.tensorboard_log)
    if not args.no_preflight:
        plan.preflight(jobs)
    results = executors.run_jobs(
        jobs, args.executor, args.workers, args.ray_address, max_seeds=args.seeds_per_process
    )
    for r in sorted(results, key=lambda r: (r.env, r.method, r.seed)):
        extra = f" (resumed at {r.resumed_from})" if r.resumed_from is not None else ""
        print(f"{r.status:8s} {r.env}/{r.method}/seed{r.seed}: {r.timesteps} steps{extra}")
        if r.error:
            print(r.error, file=sys.stderr)
    failed = [r for r in results if r.status == "failed"]
    if failed:
        print(f"{len(failed)} of {len(results)} jobs failed", file=sys.stderr)
    return 1 if failed else 0


def engines_for(engine: str, methods: list[str]) -> dict[str, list[str]]:
    """``--engine auto``: the batched engine, but SB3 for the arms only it runs
    (:data:`SB3_ONLY_ARMS`); any other value: that engine for every arm."""
    if engine != "auto":
        return {engine: methods}
    sb3 = [m for m in methods if m in SB3_ONLY_ARMS]
    batched = [m for m in methods if m not in SB3_ONLY_ARMS]
    return {k: v for k, v in (("batched", batched), ("sb3", sb3)) if v}


def _plan(args: argparse.Namespace, engine: str, methods: list[str], sac: SACConfig) -> list[Any]:
    plan = _import("plan")
    template = RunConfig(
        env_id="",
        method="none",
        seed=0,  # placeholders: plan_jobs gives each job its own
        total_steps=args.steps,
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes,
        snapshot_every=args.snapshot_every,
        frame_stack=args.frame_stack,
        beta=args.beta,
        gamma_pbrs=1.0 if args.gamma_pbrs is None else args.gamma_pbrs,
        max_episode_steps=args.max_episode_steps,
        checkpoint_dir=args.checkpoint_dir,
        registry=args.registry,
        out=args.out,
        sac=sac,
        engine=engine,
        precision=args.precision,
        keep_buffers=args.keep_buffers,
        tensorboard_log=args.tensorboard_log,
    )
    return plan.plan_jobs(parse_list(args.env), methods, args.seeds, template)


def _cmd_summarize(args: argparse.Namespace) -> int:
    sm = _import("summarize")
    if not args.no_ci:
        _require("rliable", sm.RLIABLE_MISSING)
    if args.ref_scores or args.ref_minari:  # given: they win over the registry's
        refs = sm.load_ref_scores(args.ref_scores) if args.ref_scores else {}
        for spec in args.ref_minari:
            refs.update(sm.ref_scores_from_minari(spec))
        given = ([f"--ref-scores {args.ref_scores}"] if args.ref_scores else []) + [
            f"--ref-minari {spec}" for spec in args.ref_minari
        ]
        source, why = " and ".join(given), {}
    else:
        refs, why = sm.registry_ref_scores()
        source = sm.REGISTRY_SOURCE
    opts = sm.SummaryOptions(
        window=args.window,
        baseline=args.baseline,
        ci=not args.no_ci,
        reps=args.reps,
        confidence=args.confidence,
        ref_scores=refs,
        ref_source=source,
        ref_missing=why,
        max_steps=args.max_steps,
        budgets=args.budgets,
    )
    summary = sm.summarize(args.run_dirs, args.out, opts, plots=not args.no_plots, plan=args.plan)
    print(summary.markdown)
    print("wrote " + json.dumps([str(f) for f in summary.files]), file=sys.stderr)
    return 0


def _one_line_warnings(prog: str) -> Callable[..., None]:
    """``warnings.showwarning`` for a CLI: ``prog: warning: message``, no source line."""

    def show(message: Warning | str, category: type[Warning], *args: Any, **kwargs: Any) -> None:
        print(f"{prog}: warning: {message}", file=sys.stderr)

    return show


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    prog = f"{PROG} {args.command}"
    command = {"run": _cmd_run, "summarize": _cmd_summarize}[args.command]
    with warnings.catch_warnings():  # restores the caller's warning display afterwards
        warnings.showwarning = _one_line_warnings(prog)
        return run_cli(lambda: command(args), prog, resumable=args.command == "run")
