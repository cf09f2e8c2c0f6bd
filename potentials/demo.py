"""``python -m potentials.demo``: the whole path on a small embedded default, in about a minute.

1. make three tiny Hopper datasets of different quality (scripted policies that
   see the full state) in a temporary Minari directory;
2. fit a causal upper-bound potential for ``ConfoundedHopper-v5-mask2`` (few epochs);
3. load it through ``gym.make(..., shaping=<checkpoint>)`` and run a short
   SB3 SAC ``learn`` on the shaped, confounded env, logging the true return.

No server, no download. Pass ``--out DIR`` to keep the files.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=None, help="keep datasets/checkpoint here")
    p.add_argument("--sac-steps", type=int, default=500, help="SAC steps on the shaped env")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    out = args.out or Path(tempfile.mkdtemp(prefix="confounded-demo-"))
    os.environ["MINARI_DATASETS_PATH"] = str(out / "minari")

    import gymnasium as gym
    import numpy as np

    import confounded_envs  # noqa: F401
    from potentials.causal import CausalConfig
    from potentials.collect import collect_tiny
    from potentials.fit import fit

    env_id = "ConfoundedHopper-v5-mask2"
    levels = ["tiny-random", "tiny-damped", "tiny-still"]
    print(f"[1/3] tiny datasets in {out / 'minari'}")
    ids = collect_tiny("Hopper-v5", levels, steps_per_level=2000, max_episode_steps=100)
    print(f"[2/3] causal potential for {env_id} from {ids}")
    cfg = CausalConfig(model_epochs=5, value_epochs=10, batch_size=256)
    weights, metrics = fit(env_id, "causal", ids, cfg, out / "checkpoints", progress=True)
    for ds, m in metrics["per_dataset"].items():
        print(
            f"      {ds}: mean potential {m['mean_potential']:+.2f}, "
            f"mean return-to-go {m['mean_rtg']:+.2f}"
        )
    print(f"[3/3] SAC on gym.make({env_id!r}, shaping={weights.name!r})")
    from stable_baselines3 import SAC

    env = gym.make(env_id, shaping=str(weights))
    model = SAC("MlpPolicy", env, learning_starts=100, batch_size=64, seed=0, verbose=0)
    model.learn(args.sac_steps)
    returns, shaped = [], []
    obs, _ = env.reset(seed=123)
    ret = sret = 0.0
    for _ in range(1000):
        obs, r, term, trunc, info = env.step(model.predict(obs, deterministic=True)[0])
        ret, sret = ret + info["original_reward"], sret + r
        if term or trunc:
            returns.append(ret)
            shaped.append(sret)
            ret = sret = 0.0
            obs, _ = env.reset()
    print(
        f"      {len(returns)} eval episodes: true return {np.mean(returns):.1f}, "
        f"shaped return {np.mean(shaped):.1f}"
    )
    print(f"done; files in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
