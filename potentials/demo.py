"""``python -m potentials.demo``: the whole path on a small embedded default, in under a minute.

1. make three tiny Hopper datasets of different quality (scripted policies that
   see the full state) in a temporary Minari directory;
2. fit a causal upper-bound potential for ``ConfoundedHopper-v5-mask2`` (few epochs);
3. load it through ``gym.make(..., shaping=<checkpoint>)`` and run a short
   SB3 SAC ``learn`` on the shaped, confounded env, logging the true return.

No server, no download. Without ``--out DIR`` the files go to a temporary
folder that is removed at the end; pass it to keep them. It prints its wall
time at the end: about 25 s on one core (most of it imports and the fit).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from confounded_envs.argparsing import (
    DefaultsHelpFormatter,
    OneLineErrorParser,
    add_threads_flag,
    positive_int,
)
from confounded_envs.errors import run_cli

PROG = "python -m potentials.demo"
ENV_ID = "ConfoundedHopper-v5-mask2"
LEVELS = ["tiny-random", "tiny-damped", "tiny-still"]


def _parser() -> argparse.ArgumentParser:
    p = OneLineErrorParser(
        prog=PROG,
        description="The whole path in seconds: tiny data, a causal potential, SAC on the "
        "shaped env.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument(
        "--out",
        type=Path,
        help="keep the datasets and checkpoint here (default: a temp dir, removed at the end)",
    )
    p.add_argument(
        "--sac-steps", type=positive_int, default=500, help="SAC steps on the shaped env"
    )
    add_threads_flag(p)
    return p


def _fit(out: Path) -> Path:
    from potentials.causal import CausalConfig
    from potentials.collect import collect_tiny
    from potentials.fit import fit

    print(f"[1/3] tiny datasets in {out / 'minari'}")
    ids = collect_tiny("Hopper-v5", LEVELS, steps_per_level=2000, max_episode_steps=100)
    print(f"[2/3] causal potential for {ENV_ID} from {ids}")
    cfg = CausalConfig(model_epochs=5, value_epochs=10, batch_size=256)
    weights, metrics = fit(ENV_ID, "causal", ids, cfg, out / "checkpoints", progress=True)
    for ds, m in metrics["per_dataset"].items():
        print(
            f"      {ds}: mean potential {m['mean_potential']:+.2f}, "
            f"mean return-to-go {m['mean_rtg']:+.2f}"
        )
    return weights


def _evaluate(env, model, steps: int = 1000) -> tuple[list[float], list[float]]:
    """True and shaped returns of the deterministic policy over ``steps`` env steps."""
    returns, shaped = [], []
    obs, _ = env.reset(seed=123)
    ret = sret = 0.0
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(model.predict(obs, deterministic=True)[0])
        ret, sret = ret + info["original_reward"], sret + r
        if term or trunc:
            returns.append(ret)
            shaped.append(sret)
            ret = sret = 0.0
            obs, _ = env.reset()
    return returns, shaped


def _sac(weights: Path, sac_steps: int) -> None:
    import gymnasium as gym
    import numpy as np
    from stable_baselines3 import SAC

    import confounded_envs  # noqa: F401  (registers the confounded IDs)
    from confounded_envs.benchmark.split_lr_sac import without_log_folder

    print(f"[3/3] SAC on gym.make({ENV_ID!r}, shaping={weights.name!r})")
    env = gym.make(ENV_ID, shaping=str(weights))
    model = SAC("MlpPolicy", env, learning_starts=100, batch_size=64, seed=0, verbose=0)
    without_log_folder(model).learn(sac_steps)
    returns, shaped = _evaluate(env, model)
    print(
        f"      {len(returns)} eval episodes: true return {np.mean(returns):.1f}, "
        f"shaped return {np.mean(shaped):.1f}"
    )


def _run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    import torch

    torch.set_num_threads(args.threads)
    if args.out is not None:
        _demo(args.out, args.sac_steps)
        print(f"done in {time.perf_counter() - t0:.0f} s; files in {args.out}")
        return 0
    # About 6 MB of datasets and checkpoint: gone at the end, also after an error.
    with tempfile.TemporaryDirectory(prefix="confounded-demo-") as tmp:
        _demo(Path(tmp), args.sac_steps)
    print(
        f"done in {time.perf_counter() - t0:.0f} s; temp files removed "
        "(pass --out DIR to keep them)"
    )
    return 0


def _demo(out: Path, sac_steps: int) -> None:
    """Steps 1-3 with the Minari datasets under ``out`` (the caller's setting restored)."""
    before = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(out / "minari")
    try:
        weights = _fit(out)
        _sac(weights, sac_steps)
    finally:
        if before is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = before


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    # A rerun starts over in a fresh temp dir (unless --out): nothing to resume.
    return run_cli(lambda: _run(args), PROG, resumable=args.out is not None)


if __name__ == "__main__":
    raise SystemExit(main())
