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
from dataclasses import fields, replace
from types import ModuleType
from typing import Any

from confounded_envs.argparsing import (
    DefaultsHelpFormatter,
    OneLineErrorParser,
    open_unit_interval,
    positive_int,
)
from confounded_envs.benchmark.config import (
    ARMS,
    ENGINE_OF_ARM,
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
from confounded_envs.config_fields import Flag, add_field_flags
from confounded_envs.errors import UserError, run_cli

# The default engine of `benchmark run`. It was sb3 until the learning check passed; its
# plan (docs/results/plan_learning_check.yaml, on_pass) made it "auto" (2026-12-18: pass
# at stage 2, docs/results/learning_check.md).
DEFAULT_ENGINE = "auto"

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


# `run`'s flags of RunConfig's and SACConfig's fields (config_fields.add_field_flags):
# a field has a flag --its-name, its help the field's doc, its type= from the class's
# RANGES, unless it is listed here (so a new field with a doc is a new flag, and only
# that). No flag: the job's own env, method and seed (--env, --shaping, --seeds make
# them) and the SAC settings fixed to the paper's.
_RUN_NO_FLAG = ("env_id", "method", "seed", "sac")
_SAC_NO_FLAG = (
    "ent_coef",
    "gamma",
    "tau",
    "train_freq",
    "gradient_steps",
    "target_update_interval",
)
_RUN_DEFAULTS = {f.name: f.default for f in fields(RunConfig)}
_RUN_FLAGS = {
    "total_steps": Flag("--steps"),
    # None: not given (refused with an invariant arm, which sets it), then the default.
    "gamma_pbrs": Flag(default=None, more=f" (default: {_RUN_DEFAULTS['gamma_pbrs']})"),
    # None: not given, so method recurrent gets its own engine and the others the default.
    "engine": Flag(
        choices=("auto", *ENGINES),
        default=None,
        more=f"; or auto: batched, and sb3 for framestack; method recurrent runs on its "
        f"own engine whatever the default (default: {DEFAULT_ENGINE}; docs/benchmark.md, "
        "Engines)",
    ),
    "precision": Flag(choices=PRECISIONS),
    "keep_buffers": Flag(action="store_true"),
    "tensorboard_log": Flag(metavar="DIR"),
}
_SAC_FLAGS = {
    "net_arch": Flag(
        type=_type(_net_arch), default=",".join(map(str, _D.net_arch)), more=", comma-separated"
    ),
    "device": Flag(type=_type(_device)),
}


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
    p.add_argument(
        "--seeds-per-process",
        type=positive_int,
        default=MAX_SEEDS_PER_PROCESS,
        help="batched engine: at most this many seeds in one process",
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
    g = p.add_argument_group("run settings (RunConfig)")
    add_field_flags(g, RunConfig, skip=_RUN_NO_FLAG, flags=_RUN_FLAGS)
    s = p.add_argument_group("SAC (SACConfig; defaults: the paper's online hyperparameters)")
    add_field_flags(s, SACConfig, skip=_SAC_NO_FLAG, flags=_SAC_FLAGS)


def _config_args(cls: type, args: argparse.Namespace, skip: Sequence[str]) -> dict[str, Any]:
    """The fields of ``cls`` that ``run`` has flags for, as parsed."""
    return {f.name: getattr(args, f.name) for f in fields(cls) if f.name not in skip}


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
    sac = SACConfig(**_config_args(SACConfig, args, _SAC_NO_FLAG))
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


def engines_for(engine: str | None, methods: list[str]) -> dict[str, list[str]]:
    """Each engine's arms. An arm with an engine of its own (:data:`ENGINE_OF_ARM`) gets
    it unless ``--engine`` names another (which ``RunConfig`` refuses in one line);
    ``auto``: the batched engine, but SB3 for the arms only it runs
    (:data:`SB3_ONLY_ARMS`); ``None``: :data:`DEFAULT_ENGINE`; any other value: that
    engine for the other arms."""
    given, engine = engine, engine or DEFAULT_ENGINE  # the default may itself be "auto"
    out: dict[str, list[str]] = {}
    for m in methods:
        if m in ENGINE_OF_ARM and (given is None or engine == "auto"):
            e = ENGINE_OF_ARM[m]
        elif engine == "auto":
            e = "sb3" if m in SB3_ONLY_ARMS else "batched"
        else:
            e = engine
        out.setdefault(e, []).append(m)
    return out


def _plan(args: argparse.Namespace, engine: str, methods: list[str], sac: SACConfig) -> list[Any]:
    plan = _import("plan")
    settings = _config_args(RunConfig, args, _RUN_NO_FLAG)
    if settings["gamma_pbrs"] is None:
        settings["gamma_pbrs"] = _RUN_DEFAULTS["gamma_pbrs"]
    settings.update(engine=engine, sac=sac)
    # plan_jobs sets env, method and seed; the template's method fits its engine.
    template = RunConfig(env_id="", method=methods[0], seed=0, **settings)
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
