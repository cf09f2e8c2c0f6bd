"""Transitions per CPU-second of each phase of the causal fit, on synthetic data.

    python benchmarks/fit_throughput.py [--steps 40] [--phase1-steps 300] [--rounds 3]
        [--threads 1] [--authors PATH] [--out docs/results/fit_throughput.md]

Hopper-mask2's size (10 state dims, 3 action dims), batch 1028, K = 25
alternatives, the twin value networks of ``CausalConfig`` (4 x 128). Variants:

- phase 1 ours: the behaviour policy and the state-difference model, one epoch of
  ``--phase1-steps`` minibatches (with its held-out pass and its snapshot, as in a fit);
- phase 2 one-off precompute: ``prepare_targets``, the frozen models' outputs for
  the whole dataset (done once per fit);
- phase 2 ours, fresh alternatives (no precompute): every step redraws the K
  alternatives and reruns the frozen policy and model on K x batch rows;
- phase 2 ours, precomputed, fp32 (the default) and with bf16 targets.

``--authors PATH`` adds the paper's published code (a checkout of
mateojuliani/confounding_robust_cont_control; the project never depends on it and
holds none of it): its two files are copied to a temporary folder, the one f-string
that Python 3.11 rejects (nested double quotes, in a print) is rewritten there with
single quotes, and its ``CausalUpperBoundEstimator`` is driven step by step, as its own
training loop does, on the same synthetic data: ``train_reward_probability_state_delta``
per minibatch (phase 1) and ``train_critic`` with the causal target (phase 2).

Every variant runs once per round, in a shuffled order, after one warm-up call; a
rate is transitions trained per CPU-second of this process (``time.process_time``);
a ratio to the authors' same phase is taken within each round.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import importlib.util
import io
import platform
import random
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from datetime import date
from pathlib import Path
from types import ModuleType, SimpleNamespace

import numpy as np
import torch

from confounded_envs.argparsing import add_threads_flag
from confounded_envs.errors import UserError, run_cli
from confounded_envs.provenance import machine
from potentials.causal import (
    CausalConfig,
    Prepared,
    _models,
    _phase1,
    _target,
    fit_value,
    prepare_targets,
)
from potentials.normalisation import OfflineArrays
from potentials.training import Trainer

PROG = "python benchmarks/fit_throughput.py"
AUTHORS_REPO = "mateojuliani/confounding_robust_cont_control"
AUTHORS_MODULE = "fin_train_value_state_new_continuous"
AUTHORS_FILES = (f"{AUTHORS_MODULE}.py", "fin_preprocess_offline_data.py")
AUTHORS_IMPORTS = ("torchrl", "tensorboard", "minari")
P1, P1_AUTHORS = "phase 1 ours (policy + model)", "phase 1 authors' (policy + model + reward)"
PREP = "phase 2 one-off precompute (ours)"
FRESH = "phase 2 ours, fresh alternatives (no precompute)"
FP32, BF16 = "phase 2 ours, precomputed, fp32", "phase 2 ours, precomputed, bf16 targets"
P2_AUTHORS = "phase 2 authors' (causal target, K = 25)"
D, A = 10, 3  # Hopper-mask2: 11 state dims less the masked one, 3 action dims


def synthetic(n: int, d: int = D, a: int = A, seed: int = 0) -> OfflineArrays:
    rng = np.random.default_rng(seed)
    s = rng.standard_normal((n, d)).astype(np.float32)
    return OfflineArrays(
        s=s,
        x=np.tanh(rng.standard_normal((n, a))).astype(np.float32),
        y=rng.standard_normal(n).astype(np.float32),
        s_next=(s + 0.1 * rng.standard_normal((n, d))).astype(np.float32),
        terminated=rng.random(n) < 0.001,
        truncated=rng.random(n) < 0.001,
        episode=np.arange(n) // 1000,
    )


def _cpu_rate(n: int, fn: Callable[[], object]) -> float:
    t = time.process_time()
    fn()
    return n / (time.process_time() - t)


# ---------------------------------------------------------------- the authors' code


def _fix_fstrings(src: str, name: str) -> tuple[str, list[int]]:
    """``src`` with the f-strings Python < 3.12 rejects rewritten (the double quotes nested
    in a ``{...}`` of an ``f"..."`` become single quotes), and the lines changed."""
    fixed: list[int] = []
    for _ in range(10):
        try:
            compile(src, name, "exec")
            return src, fixed
        except SyntaxError as e:
            lines = src.splitlines(keepends=True)
            no = (e.lineno or 0) - 1
            new = _requote(lines[no]) if 0 <= no < len(lines) else None
            if new is None or new == lines[no]:
                raise UserError(
                    f"--authors: {name} line {e.lineno} does not compile on Python "
                    f"{platform.python_version()} ({e.msg}), and it is not the known f-string "
                    "with nested quotes"
                ) from None
            lines[no] = new
            fixed.append(no + 1)
            src = "".join(lines)
    raise UserError(f"--authors: {name} still does not compile after {len(fixed)} fixes")


def _requote(line: str) -> str | None:
    """Nested double quotes inside the braces of ``f"..."`` strings on ``line`` as single."""
    out, i, depth, in_f = [], 0, 0, False
    while i < len(line):
        c = line[i]
        if not in_f and line.startswith('f"', i):
            out.append('f"')
            i, in_f = i + 2, True
            continue
        if in_f:
            if c == "{":
                depth += 1
            elif c == "}":
                depth = max(0, depth - 1)
            elif c == '"':
                c = "'" if depth else c
                in_f = bool(depth)
        out.append(c)
        i += 1
    return "".join(out)


def _git_commit(path: Path) -> str:
    def git(*a: str) -> str:
        r = subprocess.run(["git", "-C", str(path), *a], capture_output=True, text=True)
        return r.stdout.strip() if r.returncode == 0 else ""

    head = git("rev-parse", "HEAD")
    if not head:
        return "unknown (not a git checkout)"
    dirty = git("status", "--porcelain", "--untracked-files=no")
    return head + (" (working tree modified)" if dirty else "")


def load_authors(path: Path) -> tuple[ModuleType, str, str]:
    """``(module, commit, note)``: the authors' training module imported from a fixed
    temporary copy of ``path``; a one-line :class:`UserError` names what is missing."""
    if not path.is_dir():
        raise UserError(f"--authors {path}: no such folder (a checkout of {AUTHORS_REPO})")
    missing = [f for f in AUTHORS_FILES if not (path / f).is_file()]
    if missing:
        raise UserError(
            f"--authors {path}: no {' or '.join(missing)} there (a checkout of {AUTHORS_REPO})"
        )
    absent = [m for m in AUTHORS_IMPORTS if importlib.util.find_spec(m) is None]
    if absent:
        raise UserError(
            f"--authors: the authors' code imports {', '.join(absent)}, not installed here "
            f"(pip install {' '.join(absent)})"
        )
    tmp = Path(tempfile.mkdtemp(prefix="authors_code_"))
    notes = []
    for f in AUTHORS_FILES:
        src, fixed = _fix_fstrings((path / f).read_text(), f)
        (tmp / f).write_text(src)
        if fixed:
            notes.append(f"{f} line{'s' if len(fixed) > 1 else ''} {', '.join(map(str, fixed))}")
    sys.path.insert(0, str(tmp))
    try:
        mod = importlib.import_module(AUTHORS_MODULE)
    except Exception as e:  # their imports (torchrl's API) are theirs to keep up
        raise UserError(f"--authors: importing {AUTHORS_MODULE} failed: {e!r}") from None
    est = getattr(mod, "CausalUpperBoundEstimator", None)
    steps = ("train_critic", "train_reward_probability_state_delta")
    lacking = [m for m in steps if not hasattr(est, m)]
    if est is None or lacking:
        what = "CausalUpperBoundEstimator" + (f".{lacking[0]}" if est is not None else "")
        raise UserError(f"--authors {path}: {AUTHORS_MODULE} has no {what}")
    note = (
        "f-string fix applied on the fly to a temporary copy: " + "; ".join(notes)
        if notes
        else "no f-string fix needed"
    )
    return mod, _git_commit(path), note


class Authors:
    """The authors' estimator on the synthetic data, driven as their training loop does:
    contiguous minibatches of the (already random) data, one step function call each."""

    def __init__(self, mod: ModuleType, arrays: OfflineArrays, cfg: CausalConfig):
        s = torch.from_numpy(arrays.s)
        n = len(s)
        col = lambda v: torch.as_tensor(v).reshape(n, 1)  # noqa: E731
        self.s, self.a, self.sp = s, torch.from_numpy(arrays.x), torch.from_numpy(arrays.s_next)
        self.r = col(arrays.y).float()
        self.d, self.trunc = col(arrays.terminated).int(), col(arrays.truncated).int()
        self.h = col(np.arange(n) % 1000).int()  # their step counter (unused by the target)
        self.n, self.batch = n, cfg.batch_size
        with contextlib.redirect_stdout(io.StringIO()):  # it prints the state statistics
            self.agent = mod.CausalUpperBoundEstimator(
                state_dim=D,
                action_dim=A,
                state_mean=s.mean(0, keepdim=True),
                state_std=s.std(0, keepdim=True),
                max_action=1,
                max_location=1,
                max_h=998,
                max_reward=float(self.r.max()),
                min_reward=float(self.r.min()),
                mean_reward=float(self.r.mean()),
                std_reward=float(self.r.std()),
                device=torch.device("cpu"),
                args=SimpleNamespace(loss_function="mse"),
                gamma=cfg.gamma,
                tau=cfg.tau,
                observed_policy_lr=cfg.policy_lr,
                state_delta_lr=cfg.model_lr,
                q_critic_lr=cfg.value_lr,
                actor_lr=cfg.policy_lr,
                optimal_state_lr=1e-5,
            )

    def _batches(self):
        for i in range(0, self.n, self.batch):
            sl = slice(i, i + self.batch)
            yield self.s[sl], self.a[sl], self.sp[sl], self.r[sl], self.d[sl], self.h[sl], sl

    def phase1(self) -> None:
        """Their pretraining epoch: truncated rows masked out, then one call per batch."""
        for s, a, sp, r, d, h, sl in self._batches():
            m = (self.trunc[sl] == 0).squeeze(-1)
            self.agent.train_reward_probability_state_delta(
                s[m], a[m], sp[m], r[m], d[m], h[m], epoch=0
            )

    def phase2(self) -> None:
        """Their value epoch: ``train_critic`` with the paper's settings (causal target,
        b as the best reward, max over the alternatives, Polyak every 3 steps)."""
        for step, (s, a, sp, r, d, h, sl) in enumerate(self._batches()):
            loss, *_ = self.agent.train_critic(
                s, a, sp, r, d, h, self.trunc[sl], soft_update=True,
                overall_step_count=step, policy_delay=3, target_function="causal",
                norm_rewards=True, mean_norm=True, reward_type="b_norm",
                max_best_state=True, max_reward=True, switch=1,
            )  # fmt: skip
            loss.item()


# ---------------------------------------------------------------- the variants


def variants(
    steps: int,
    steps1: int,
    steps16: int,
    cfg: CausalConfig,
    authors: ModuleType | None,
    tmp: Path,
):
    """``{name: () -> transitions per CPU-second}``: phase 2 on ``steps`` minibatches of
    data (bf16 targets on the first ``steps16``: slow where bf16 is emulated), phase 1 on
    ``steps1`` (its epochs are cheap: a longer one keeps the per-epoch snapshot near its
    share in a real fit)."""
    n, n1 = cfg.batch_size * steps, cfg.batch_size * steps1
    arrays, arrays1 = synthetic(n), synthetic(n1, seed=1)
    t, t1 = arrays.tensors(), arrays1.tensors()
    policy, model = _models(D, A, cfg)
    with torch.no_grad():
        prep = prepare_targets(policy, model, t, cfg)
    n_train = n1 - max(1, int(cfg.val_fraction * n1))  # phase 1 trains on the rest
    runs = iter(range(10**9))

    def trainer(name: str) -> Trainer:  # a fresh folder: never resume the previous call
        return Trainer(tmp / f"{name}_{next(runs)}", {}, 0, progress=False)

    def phase2(name: str, c: CausalConfig, pr, rows: int = n) -> Callable[[], float]:
        tt = {k: v[:rows] for k, v in t.items()}
        if pr is not None:
            pr = Prepared(pr.p[:rows], pr.s_alt[:rows], pr.s_next[:rows])
        return lambda: _cpu_rate(
            rows,
            lambda: fit_value(tt, pr, c, trainer(name), 1.0, -100.0, 100.0, (policy, model)),
        )

    out: dict[str, Callable[[], float]] = {
        P1: lambda: _cpu_rate(n_train, lambda: _phase1(t1, policy, model, cfg, trainer("p1"))),
        PREP: lambda: _cpu_rate(n, lambda: prepare_targets(policy, model, t, cfg)),
        FRESH: phase2("fresh", replace(cfg, fresh_alternatives=True), None),
        FP32: phase2("fp32", cfg, prep),
        BF16: phase2("bf16", replace(cfg, bf16_targets=True), prep, cfg.batch_size * steps16),
    }
    if authors is not None:
        a, a1 = Authors(authors, arrays, cfg), Authors(authors, arrays1, cfg)
        out[P1_AUTHORS] = lambda: _cpu_rate(n1, a1.phase1)
        out[P2_AUTHORS] = lambda: _cpu_rate(n, a.phase2)
    return out, (t, prep, policy, model)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=40, help="phase-2 steps timed per variant")
    p.add_argument("--phase1-steps", type=int, default=300, help="phase-1 steps per variant")
    p.add_argument("--bf16-steps", type=int, default=None, help="bf16 steps (default: --steps)")
    p.add_argument("--rounds", type=int, default=3, help="rounds of every variant, shuffled")
    p.add_argument("--authors", type=Path, default=None, help=f"a checkout of {AUTHORS_REPO}")
    p.add_argument("--agreement-epochs", type=int, default=3, help="bf16 vs fp32 fit; 0: skip")
    add_threads_flag(p)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args()
    args.bf16_steps = args.steps if args.bf16_steps is None else args.bf16_steps
    steps = (args.steps, args.phase1_steps, args.bf16_steps)
    if min(steps) < 2 or args.bf16_steps > args.steps or args.rounds < 1:
        raise UserError(
            "--steps, --phase1-steps and --bf16-steps must be >= 2 (--bf16-steps at most "
            "--steps), --rounds >= 1"
        )
    if args.agreement_epochs < 0:
        raise UserError(f"--agreement-epochs must be >= 0, got {args.agreement_epochs}")
    authors, commit, note = load_authors(args.authors) if args.authors else (None, "", "")
    torch.set_num_threads(args.threads)
    cfg = CausalConfig(model_epochs=1, value_epochs=1)
    tmp = Path(tempfile.mkdtemp(prefix="fit_throughput_"))
    for fn in variants(2, 2, 2, cfg, authors, tmp / "warm")[0].values():
        fn()  # warm-up: first-call costs (allocator, kernels) out of the timings
    vs, (t, prep, policy, model) = variants(*steps, cfg, authors, tmp)
    rates: dict[str, list[float]] = {k: [] for k in vs}
    rng = random.Random(0)
    for r in range(args.rounds):
        order = list(vs)
        rng.shuffle(order)
        for name in order:
            rates[name].append(vs[name]())
            print(f"round {r}: {name}: {rates[name][-1]:,.0f} transitions/CPU-s", file=sys.stderr)
    err = _bf16_error(cfg, prep, t)
    if args.agreement_epochs:
        err.update(_bf16_fit_agreement(cfg, prep, t, tmp, policy, model, args.agreement_epochs))
    text = _report(rates, err, args, cfg, commit, note)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)


def _bf16_error(cfg: CausalConfig, prep, t) -> dict[str, float]:
    """Targets of one batch under bf16 autocast vs fp32, with trained-scale values."""
    from potentials.nets import HeadsMLP

    torch.manual_seed(0)
    v = HeadsMLP(D, 2, cfg.hidden, cfg.value_layers)
    with torch.no_grad():  # scale the output layer so values span ~[-50, 50] as in real fits
        v.weights[-1].mul_(50.0)
    idx = torch.arange(cfg.batch_size)
    args = (
        prep.p[idx],
        prep.s_alt[idx],
        prep.s_next[idx],
        t["y"][idx],
        t["terminated"][idx].float(),
        1.0,
        -100.0,
        100.0,
    )
    with torch.no_grad():
        y32 = _target(v, *args, cfg)
        y16 = _target(v, *args, replace(cfg, bf16_targets=True))
    d = (y16 - y32).abs()
    return {"max_abs": float(d.max()), "mean_abs": float(d.mean()), "target_std": float(y32.std())}


def _bf16_fit_agreement(cfg, prep, t, tmp, policy, model, epochs: int) -> dict[str, float]:
    """Train phase 2 for a few epochs with fp32 and with bf16 targets; compare the values."""
    out = {}
    for name, c in (("fp32", cfg), ("bf16", replace(cfg, bf16_targets=True))):
        c = replace(c, value_epochs=epochs)
        tr = Trainer(tmp / f"agree_{name}", {}, 0, progress=False)
        v, _ = fit_value(t, prep, c, tr, 1.0, -100.0, 100.0, (policy, model))
        with torch.no_grad():
            out[name] = v(t["s"][:8192]).min(0).values
    diff = (out["bf16"] - out["fp32"]).abs()
    corr = torch.corrcoef(torch.stack([out["bf16"], out["fp32"]]))[0, 1]
    return {
        "epochs": epochs,
        "fit_mean_abs_diff": float(diff.mean()),
        "fit_value_std": float(out["fp32"].std()),
        "fit_corr": float(corr),
    }


def _native_bf16() -> bool:
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return "avx512_bf16" in flags or "amx_bf16" in flags


def _ratio(rates, num: str, den: str) -> tuple[float, float, float]:
    r = [a / b for a, b in zip(rates[num], rates[den], strict=True)]
    return statistics.median(r), min(r), max(r)


WHAT_IS_TIMED = [
    "What is timed (CPU time of this process, one call = one epoch over the same data):",
    "- phase 1 ours: `potentials.causal._phase1`, one epoch; counted: the 95% training "
    "split; included: the 5% held-out pass and the epoch's snapshot. Networks: a 3x128 "
    "tanh-Gaussian policy and a 3x128 Gaussian state-difference model (NLL).",
    "- phase 1 authors': `train_reward_probability_state_delta` per contiguous minibatch "
    "(truncated rows masked out, as their loop does). Networks, as their code builds them: a "
    "tanh-Gaussian policy of hidden width 1 (their code passes max_action = 1 as hidden_dim), "
    "a 3x256 state-delta regression (MSE) and a 3x256 reward model (MSE).",
    "- phase 2 ours: `potentials.causal.fit_value`, one epoch, with its snapshot; precomputed: "
    "the twin value nets only (target on 26 x batch rows); fresh: plus the policy and the "
    "model on the 25 alternatives every step.",
    "- phase 2 authors': `train_critic` per minibatch (causal target, b as the best reward, "
    "max over the alternatives, Polyak every 3 steps): per step the policy, the state-delta "
    "and the reward model on 26 x batch rows, the two target critics on 26 x batch rows, "
    "then two 4x128 critics updated one after the other.",
]


def _report(rates, err, args, cfg: CausalConfig, commit: str, note: str) -> str:
    med = {k: statistics.median(v) for k, v in rates.items()}
    authors = P2_AUTHORS in rates
    native = _native_bf16()
    of = {P1: P1_AUTHORS, FRESH: P2_AUTHORS, FP32: P2_AUTHORS, BF16: P2_AUTHORS}
    rows = []
    for k, v in rates.items():
        ratio = ""
        if authors and k in of:
            r = _ratio(rates, k, of[k])
            ratio = f"{r[0]:.2f}x [{r[1]:.2f}, {r[2]:.2f}]"
        elif k in (P1_AUTHORS, P2_AUTHORS):
            ratio = "1.00x"
        rows.append(f"| {k} | {med[k]:,.0f} | {min(v):,.0f}-{max(v):,.0f} | {ratio} |")
    cmd = " ".join(["python benchmarks/fit_throughput.py", *sys.argv[1:]])
    bf16 = (
        "native bf16 (AVX512-BF16/AMX)"
        if native
        else "no native bf16 on this CPU (AVX512-BF16/AMX absent): the bf16 rows are emulated"
    )
    lines = [
        "## Causal fit throughput (benchmarks/fit_throughput.py)",
        "",
        f"Command: `{cmd}`  ",
        f"Date {date.today().isoformat()}; machine: {machine()}, "
        f"{args.threads} torch thread(s), torch {torch.__version__}, Python "
        f"{platform.python_version()}; {bf16}.  ",
        f"Batch {cfg.batch_size}, K = {cfg.n_alternatives}, {D} state / {A} action dims "
        f"(Hopper-mask2), twin {cfg.value_layers}x{cfg.hidden} value nets; {args.steps} "
        f"minibatches per phase-2 variant per round ({args.bf16_steps} with bf16 targets, "
        f"{args.phase1_steps} for phase 1), "
        f"{args.rounds} rounds (every variant once a "
        "round, shuffled), after one warm-up call each.",
    ]
    if authors:
        lines.append(f"Authors' code: {AUTHORS_REPO} at commit {commit}; {note}.")
    lines += [
        "",
        "| variant | transitions per CPU-second (median) | over rounds | "
        "ratio to the authors' same phase: median [min, max] over rounds |",
        "|---|---:|---:|---:|",
        *rows,
        "",
    ]
    if authors:
        lines += [*WHAT_IS_TIMED, ""]
        targets = ((P1, 3.0), (FP32, 5.0), (BF16, 12.0))
        for k, goal in targets:
            r = _ratio(rates, k, of[k])[0]
            verdict = "met" if r >= goal else "not met"
            if k == BF16 and not native:
                verdict += " (cannot be judged here: bf16 is emulated on this CPU)"
            lines.append(f"- target {k} >= {goal:g}x the authors': {r:.2f}x, {verdict}")
        lines.append("")
    lines.append(
        f"bf16 target error on one batch: max {err['max_abs']:.3g}, mean {err['mean_abs']:.3g} "
        f"(target std {err['target_std']:.3g})."
    )
    if "epochs" in err:
        lines.append(
            f"After {err['epochs']} epoch(s) of phase 2 from the same start, bf16 vs fp32 values: "
            f"mean |diff| {err['fit_mean_abs_diff']:.3g} (value std {err['fit_value_std']:.3g}), "
            f"correlation {err['fit_corr']:.4f}."
        )
    else:
        lines.append("The bf16 vs fp32 fit agreement was not run (--agreement-epochs 0).")
    paper = CausalConfig()  # the paper's 50 + 200 epochs

    def hours(p1: str, p2: str, prep: bool) -> float:
        sec = paper.model_epochs / med[p1] + paper.value_epochs / med[p2]
        return 1e6 * (sec + (1 / med[PREP] if prep else 0.0)) / 3600

    full = [
        (f"ours, phase 2 {k.split(', ', 1)[1]}", hours(P1, k, k != FRESH))
        for k in (FRESH, FP32, BF16)
    ]
    if authors:
        full.append(("the authors' code", hours(P1_AUTHORS, P2_AUTHORS, False)))
    lines += [
        "",
        f"Full fit of 1M transitions ({paper.model_epochs} + {paper.value_epochs} epochs) at "
        "these rates, CPU-hours: " + "; ".join(f"{k}: {h:.1f}" for k, h in full),
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(run_cli(main, PROG, resumable=False))
