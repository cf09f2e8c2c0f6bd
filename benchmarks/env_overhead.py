"""Steps/s of raw, masked and masked+shaped Hopper-v5, single env and a vector env of 8.

    python benchmarks/env_overhead.py [--steps 20000] [--repeats 5] [--out docs/performance.md]

Time is the process's CPU time (``time.process_time``), with BLAS on one
thread, so that other jobs on the machine inflate the figures less than
wall-clock would. The shaped envs use a potential of the paper's size (twin V nets, 4 hidden
layers of 128), random weights (speed does not depend on them). Trials of the
variants are interleaved and the median is reported, to damp the noise of a
shared 2-core machine. For reference it also times one torch forward per step,
the implementation the numpy potential replaces.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: one thread, honest CPU time
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from datetime import date  # noqa: E402
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import confounded_envs  # noqa: E402, F401
from confounded_envs.testing import write_random_checkpoint  # noqa: E402

ID = "ConfoundedHopper-v5-mask2"


def _time_single(env: gym.Env, actions: np.ndarray) -> float:
    env.reset(seed=0)
    t = time.process_time()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return len(actions) / (time.process_time() - t)


def _time_vector(envs: gym.vector.VectorEnv, actions: np.ndarray) -> float:
    envs.reset(seed=0)
    t = time.process_time()
    for a in actions:
        envs.step(a)
    return len(actions) * envs.num_envs / (time.process_time() - t)


class TorchPotential:
    """One torch call per step: the baseline the numpy hot path must beat."""

    batched = True

    def __init__(self, obs_dim: int):
        import torch

        torch.set_num_threads(1)
        layers = []
        for a, b in zip([obs_dim, 128, 128, 128, 128], [128, 128, 128, 128, 1], strict=True):
            layers += [torch.nn.Linear(a, b), torch.nn.ReLU()]
        self.nets = [torch.nn.Sequential(*layers[:-1]) for _ in range(2)]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        import torch

        with torch.no_grad():
            x = torch.as_tensor(obs, dtype=torch.float32)
            return torch.minimum(self.nets[0](x), self.nets[1](x))[:, 0].numpy()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=20000, help="env steps per single-env trial")
    p.add_argument("--repeats", type=int, default=5, help="interleaved trials per variant")
    p.add_argument("--out", type=Path, default=None, help="write a markdown report here")
    args = p.parse_args()

    tmp = Path(tempfile.mkdtemp())
    write_random_checkpoint(tmp / ID / "causal", hidden=(128, 128, 128, 128))
    rng = np.random.default_rng(0)
    single_actions = rng.uniform(-1, 1, size=(args.steps, 3))
    vec_actions = rng.uniform(-1, 1, size=(args.steps // 8, 8, 3))
    single = {
        "raw": gym.make("Hopper-v5"),
        "masked": gym.make(ID),
        "masked+shaped (numpy)": gym.make(ID, shaping="causal", checkpoint_dir=tmp),
        "masked+shaped (torch, reference)": gym.make(ID, shaping=TorchPotential(10)),
    }
    vec_kw = dict(num_envs=8, vectorization_mode="vector_entry_point")
    vector = {
        "raw": gym.make_vec("Hopper-v5", num_envs=8, vectorization_mode="sync"),
        "masked": gym.make_vec(ID, **vec_kw),
        "masked+shaped (batched)": gym.make_vec(ID, shaping="causal", checkpoint_dir=tmp, **vec_kw),
        "masked+shaped (per-env wrappers)": gym.make_vec(
            ID, num_envs=8, vectorization_mode="sync", shaping="causal", checkpoint_dir=tmp
        ),
    }
    res_s: dict[str, list[float]] = {k: [] for k in single}
    res_v: dict[str, list[float]] = {k: [] for k in vector}
    for _ in range(args.repeats):
        for k, e in single.items():
            res_s[k].append(_time_single(e, single_actions))
        for k, e in vector.items():
            res_v[k].append(_time_vector(e, vec_actions))
    med_s = {k: statistics.median(v) for k, v in res_s.items()}
    med_v = {k: statistics.median(v) for k, v in res_v.items()}
    report = _report(med_s, med_v, args)
    print(report)
    if args.out:
        args.out.write_text(report)


def _report(med_s: dict[str, float], med_v: dict[str, float], args) -> str:
    raw, vmask = med_s["raw"], med_v["masked"]
    us = {k: 1e6 / v for k, v in med_s.items()}
    lines = [
        "| variant | steps/s | us/step | ratio |",
        "|---|---:|---:|---:|",
        *[
            f"| single: {k} | {v:,.0f} | {us[k]:.1f} | {v / raw:.3f} of raw |"
            for k, v in med_s.items()
        ],
        *[
            f"| vector x8: {k} | {v:,.0f} | {1e6 / v:.1f} | {v / vmask:.3f} of vector masked |"
            for k, v in med_v.items()
        ],
    ]
    targets = [
        ("masked >= 0.97 of raw (single)", med_s["masked"] / raw, 0.97),
        ("shaped >= 0.85 of raw (single)", med_s["masked+shaped (numpy)"] / raw, 0.85),
        (
            "batched vector shaped >= 0.95 of vector masked",
            med_v["masked+shaped (batched)"] / vmask,
            0.95,
        ),
    ]
    checks = [
        f"- {name}: {val:.3f} {'PASS' if val >= tgt else 'FAIL'}" for name, val, tgt in targets
    ]
    pot_us = us["masked+shaped (numpy)"] - us["masked"]
    torch_us = us["masked+shaped (torch, reference)"] - us["masked"]
    cpu = platform.processor() or platform.machine()
    return "\n".join(
        [
            "## Env overhead (benchmarks/env_overhead.py)",
            "",
            "Command: `python benchmarks/env_overhead.py "
            f"--steps {args.steps} --repeats {args.repeats}`  ",
            f"Machine: {os.cpu_count()} CPUs ({cpu}), Python {platform.python_version()}, "
            f"date {date.today().isoformat()}. "
            f"Median of {args.repeats} interleaved trials, CPU time.",
            "",
            *lines,
            "",
            f"Potential cost per step: numpy {pot_us:.1f} us, torch {torch_us:.1f} us.",
            "",
            *checks,
            "",
        ]
    )


if __name__ == "__main__":
    main()
