"""Steps/s of raw, masked and masked+shaped Hopper-v5, single env and a vector env of 8.

    python benchmarks/env_overhead.py [--steps 1000] [--rounds 40] [--out docs/performance.md]

Time is the process's CPU time (``time.process_time``), with BLAS on one
thread, so that other jobs on the machine inflate the figures less than
wall-clock would. The shaped envs use a potential of the paper's size (twin V nets, 4 hidden
layers of 128), random weights (speed does not depend on them). Trials are short and
interleaved, and each ratio is the median over rounds of a variant against its
reference in the same round, to damp the drift of a shared 2-core machine. For
reference it also times one torch forward per step, the implementation the numpy
potential replaces.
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
from dataclasses import dataclass  # noqa: E402
from datetime import date  # noqa: E402
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import confounded_envs  # noqa: E402, F401
from confounded_envs.provenance import machine  # noqa: E402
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
    p.add_argument("--steps", type=int, default=1000, help="env steps per trial")
    p.add_argument("--rounds", type=int, default=40, help="rounds of one trial per variant")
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
    # Many short trials, the variants of a round back to back in alternating order, and
    # the median of the per-round ratios: on a shared VM the speed drifts over seconds,
    # and pairing each variant with its reference in the same round cancels the drift
    # that long trials run one after the other would put into the ratio.
    res_s: dict[str, list[float]] = {k: [] for k in single}
    res_v: dict[str, list[float]] = {k: [] for k in vector}
    for r in range(args.rounds):
        order = 1 if r % 2 == 0 else -1
        for k, e in list(single.items())[::order]:
            res_s[k].append(_time_single(e, single_actions))
        for k, e in list(vector.items())[::order]:
            res_v[k].append(_time_vector(e, vec_actions))
    report = _report(_summary(res_s, "raw"), _summary(res_v, "masked"), args)
    print(report)
    if args.out:
        args.out.write_text(report)


@dataclass
class Summary:
    """Median steps/s of each variant and the quartiles of its per-round ratio to a reference."""

    rate: dict[str, float]
    ratio: dict[str, tuple[float, float, float]]  # (q1, median, q3)


def _summary(res: dict[str, list[float]], ref: str) -> Summary:
    rate = {k: statistics.median(v) for k, v in res.items()}
    ratio = {}
    for k, v in res.items():
        q1, q2, q3 = statistics.quantiles([a / b for a, b in zip(v, res[ref], strict=True)], n=4)
        ratio[k] = (q1, q2, q3)
    return Summary(rate, ratio)


def _report(single: Summary, vector: Summary, args) -> str:
    def rows(summary: Summary, prefix: str, ref: str) -> list[str]:
        return [
            f"| {prefix}{k} | {v:,.0f} | {1e6 / v:.1f} | {summary.ratio[k][1]:.3f} "
            f"[{summary.ratio[k][0]:.3f}, {summary.ratio[k][2]:.3f}] of {ref} |"
            for k, v in summary.rate.items()
        ]

    lines = [
        "| variant | steps/s | us/step | ratio: median [quartiles] over rounds |",
        "|---|---:|---:|---:|",
        *rows(single, "single: ", "raw"),
        *rows(vector, "vector x8: ", "vector masked"),
    ]
    targets = [
        ("masked >= 0.97 of raw (single)", single.ratio["masked"][1], 0.97),
        ("shaped >= 0.85 of raw (single)", single.ratio["masked+shaped (numpy)"][1], 0.85),
        (
            "batched vector shaped >= 0.95 of vector masked",
            vector.ratio["masked+shaped (batched)"][1],
            0.95,
        ),
    ]
    checks = [
        f"- {name}: {val:.3f} {'PASS' if val >= tgt else 'FAIL'}" for name, val, tgt in targets
    ]
    us = {k: 1e6 / v for k, v in single.rate.items()}
    pot_us = us["masked+shaped (numpy)"] - us["masked"]
    torch_us = us["masked+shaped (torch, reference)"] - us["masked"]
    vus = {k: 1e6 / v * 8 for k, v in vector.rate.items()}  # per vector step of 8
    vpot_us = vus["masked+shaped (batched)"] - vus["masked"]
    return "\n".join(
        [
            "## Env overhead (benchmarks/env_overhead.py)",
            "",
            "Command: `python benchmarks/env_overhead.py "
            f"--steps {args.steps} --rounds {args.rounds}`  ",
            f"Machine: {machine()}, Python {platform.python_version()}, "
            f"date {date.today().isoformat()}. {args.rounds} rounds of {args.steps}-step "
            "trials (vector: the same number of env steps), variants in alternating order "
            "within a round; CPU time.",
            "",
            *lines,
            "",
            f"Potential cost per step: numpy {pot_us:.1f} us, torch {torch_us:.1f} us; "
            f"batched shaping per vector step of 8: {vpot_us:.1f} us.",
            "",
            *checks,
            "",
        ]
    )


if __name__ == "__main__":
    main()
