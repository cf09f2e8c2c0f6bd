"""Transitions/s of each phase of the causal fit at the paper's settings, on synthetic data.

    python benchmarks/fit_throughput.py [--steps 40] [--threads 1] [--out docs/fit_throughput.md]

Hopper's masked size (10 state dims, 3 action dims), batch 1028, K = 25
alternatives, twin 4x128 value networks. Phase 2 is timed three ways:

- reference: every step redraws the K alternatives and reruns the frozen
  policy and state-difference model on all K x batch rows (``--fresh-alternatives``);
- precomputed: the frozen models' outputs made once for the whole dataset,
  phase 2 runs only the value networks (the default);
- precomputed + bf16: the target networks under ``torch.autocast(bfloat16)``,
  with the error of the bf16 targets against fp32 ones reported.
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from dataclasses import replace
from datetime import date
from pathlib import Path

import numpy as np
import torch

from confounded_envs.argparsing import add_threads_flag
from potentials.causal import (
    CausalConfig,
    _models,
    _phase1,
    _target,
    fit_value,
    prepare_targets,
)
from potentials.normalisation import OfflineArrays
from potentials.training import Trainer


def synthetic(n: int, d: int = 10, a: int = 3, seed: int = 0) -> OfflineArrays:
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


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=40, help="gradient steps timed per variant")
    add_threads_flag(p)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    cfg = CausalConfig(model_epochs=1, value_epochs=1)
    n = cfg.batch_size * args.steps
    arr = synthetic(n)
    t = arr.tensors()
    tmp = Path(tempfile.mkdtemp())
    policy, model = _models(10, 3, cfg)
    res = {}
    res["phase 1 (policy + model)"] = n / _timed(
        lambda: _phase1(t, policy, model, cfg, Trainer(tmp / "p1", {}, 0, progress=False))
    )
    policy.requires_grad_(False)
    model.requires_grad_(False)
    prep_time = _timed(lambda: prepare_targets(policy, model, t, cfg))
    prep = prepare_targets(policy, model, t, cfg)
    res["phase 2 one-off precompute"] = n / prep_time

    def run2(name, c, pr):
        tr = Trainer(tmp / name, {}, 0, progress=False)
        return n / _timed(lambda: fit_value(t, pr, c, tr, 1.0, -100.0, 100.0, (policy, model)))

    res["phase 2 reference (fresh alternatives)"] = run2(
        "ref", replace(cfg, fresh_alternatives=True), None
    )
    res["phase 2 precomputed, fp32"] = run2("fp32", cfg, prep)
    res["phase 2 precomputed, bf16 targets"] = run2("bf16", replace(cfg, bf16_targets=True), prep)
    err = _bf16_error(cfg, prep, t)
    err.update(_bf16_fit_agreement(cfg, prep, t, tmp, policy, model))
    print(_report(res, err, args, cfg))
    if args.out:
        args.out.write_text(_report(res, err, args, cfg))


def _bf16_error(cfg: CausalConfig, prep, t) -> dict[str, float]:
    """Targets of one batch under bf16 autocast vs fp32, with trained-scale values."""
    from potentials.nets import HeadsMLP

    torch.manual_seed(0)
    v = HeadsMLP(10, 2, cfg.hidden, cfg.value_layers)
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


def _bf16_fit_agreement(cfg, prep, t, tmp, policy, model, epochs: int = 3) -> dict[str, float]:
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
        "fit_mean_abs_diff": float(diff.mean()),
        "fit_value_std": float(out["fp32"].std()),
        "fit_corr": float(corr),
    }


def _report(res: dict[str, float], err: dict[str, float], args, cfg: CausalConfig) -> str:
    rows = [f"| {k} | {v:,.0f} |" for k, v in res.items()]
    ref = res["phase 2 reference (fresh alternatives)"]
    fast = res["phase 2 precomputed, fp32"]
    paper = CausalConfig()  # the paper's 50 + 200 epochs
    full = {
        k: 1e6
        * (
            paper.model_epochs / res["phase 1 (policy + model)"]
            + 1 / res["phase 2 one-off precompute"]
            + paper.value_epochs / res[k]
        )
        / 3600
        for k in (
            "phase 2 reference (fresh alternatives)",
            "phase 2 precomputed, fp32",
            "phase 2 precomputed, bf16 targets",
        )
    }
    return "\n".join(
        [
            "## Causal fit throughput (benchmarks/fit_throughput.py)",
            "",
            f"Command: `python benchmarks/fit_throughput.py --steps {args.steps} "
            f"--threads {args.threads}`  ",
            f"Machine: {platform.machine()}, {args.threads} torch threads, "
            f"torch {torch.__version__}, date {date.today().isoformat()}. "
            f"Batch {cfg.batch_size}, K = {cfg.n_alternatives}, "
            "10 state / 3 action dims, twin 4x128 value nets.",
            "",
            "| phase | transitions/s |",
            "|---|---:|",
            *rows,
            "",
            f"Phase 2 speed-up of precomputation: {fast / ref:.1f}x (fp32), "
            f"{res['phase 2 precomputed, bf16 targets'] / ref:.1f}x (bf16 targets).",
            f"bf16 target error on one batch: max {err['max_abs']:.3g}, mean {err['mean_abs']:.3g} "
            f"(target std {err['target_std']:.3g}). After {3} epochs of phase 2 from the same "
            f"start, bf16 vs fp32 values: mean |diff| {err['fit_mean_abs_diff']:.3g} "
            f"(value std {err['fit_value_std']:.3g}), correlation {err['fit_corr']:.4f}.",
            "",
            f"Full fit of 1M transitions ({paper.model_epochs} + {paper.value_epochs} epochs), "
            "hours: " + ", ".join(f"{k.split('phase 2 ')[1]}: {h:.1f}" for k, h in full.items()),
            "",
        ]
    )


if __name__ == "__main__":
    main()
