"""What ``import confounded_envs`` costs beyond ``import gymnasium``, in fresh processes.

    python benchmarks/import_time.py [--rounds 15]

Each round starts a new interpreter that imports gymnasium, then confounded_envs, and
reports both wall times (``time.perf_counter``); the median over rounds is printed, with
the quartiles. Every process that imports the package pays this (each ``AsyncVectorEnv``
worker among them). numba and scipy (about 0.8 s) load only when a potential is first
evaluated (``confounded_envs/_kernels.py``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import numpy as np

_CHILD = (
    "import time, json; t = time.perf_counter(); import gymnasium; t1 = time.perf_counter(); "
    "import confounded_envs; t2 = time.perf_counter(); import sys; "
    "print(json.dumps([t1 - t, t2 - t1, 'numba' in sys.modules, 'scipy' in sys.modules]))"
)


def measure(rounds: int) -> dict[str, float | bool]:
    gym, ours, numba, scipy = [], [], False, False
    for _ in range(rounds):
        out = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True)
        g, c, n, s = json.loads(out.stdout)
        gym.append(g)
        ours.append(c)
        numba, scipy = numba or n, scipy or s
    q = np.percentile(ours, [25, 50, 75])
    return {"gymnasium_s": float(np.median(gym)), "confounded_envs_s": float(q[1]),
            "q25": float(q[0]), "q75": float(q[2]), "numba_loaded": numba,
            "scipy_loaded": scipy}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15)
    args = parser.parse_args(argv)
    r = measure(args.rounds)
    print(
        f"import gymnasium: {r['gymnasium_s']:.3f} s; import confounded_envs after it: "
        f"{r['confounded_envs_s']:.3f} s (quartiles {r['q25']:.3f}-{r['q75']:.3f}), "
        f"median of {args.rounds} fresh processes; numba loaded: {r['numba_loaded']}, "
        f"scipy loaded: {r['scipy_loaded']}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
