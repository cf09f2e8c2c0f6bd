"""Power of a two-arm comparison of seeds, single-look or group-sequential, by simulation.

    python benchmarks/power_analysis.py [--d 0.33,0.5,0.76,1.0] [--looks 10,20] [--alpha 0.05]
        [--sims 20000]

Seeds' scores are drawn normal with unit variance, the treated arm shifted by ``d``
(Cohen's d). Each look tests "treated above baseline" with Welch's t (a stand-in for the
permutation test the plans use: their powers agree closely at these sizes and the exact
permutation is too slow to simulate) against the nominal level of the Lan-DeMets
O'Brien-Fleming boundary of that look (``benchmark/sequential.py``), so the design's
overall one-sided level is ``alpha``. Futility ("opposite"): stop at an interim look when
Z crosses the boundary the other way. Prints, per d: the power of single looks at each
size and of the sequential design, its chance to stop at each look, and its expected
seeds per arm.
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy import stats

from confounded_envs.benchmark.sequential import boundaries, nominal_level


def _pvals(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Welch p (a above b) and the z of the statistic, per simulated row."""
    t, p2 = stats.ttest_ind(a, b, axis=1, equal_var=False)
    p = np.where(t > 0, p2 / 2, 1 - p2 / 2)
    return p, t


def simulate(d: float, looks: list[int], alpha: float, sims: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    n_max = looks[-1]
    base = rng.normal(size=(sims, n_max))
    treat = rng.normal(size=(sims, n_max)) + d
    t_frac = np.array(looks) / n_max
    c = boundaries("obrien-fleming", t_frac, alpha, sides=1)
    levels = nominal_level(c, sides=1)
    active = np.ones(sims, bool)
    reject = np.zeros(sims, bool)
    stop_at = np.full(sims, len(looks) - 1)
    for k, n in enumerate(looks):
        p, t = _pvals(treat[:, :n], base[:, :n])
        hit = active & (p <= levels[k])
        reject |= hit
        final = k == len(looks) - 1
        futile = active & ~hit & (stats.norm.isf(p) <= -c[k]) & (not final)
        stop = hit | futile
        stop_at[active & stop] = k
        active &= ~stop
    single = {n: float((_pvals(treat[:, :n], base[:, :n])[0] <= alpha).mean()) for n in looks}
    return {
        "d": d,
        "boundaries": c,
        "levels": levels,
        "power": float(reject.mean()),
        "stop_share": [float((stop_at == k).mean()) for k in range(len(looks))],
        "expected_seeds": float(np.mean(np.array(looks)[stop_at])),
        "single": single,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--d", default="0.33,0.5,0.76,1.0")
    parser.add_argument("--looks", default="10,20", help="cumulative seeds per arm at each look")
    parser.add_argument("--alpha", type=float, default=0.05)
    parser.add_argument("--sims", type=int, default=20000)
    args = parser.parse_args(argv)
    looks = [int(x) for x in args.looks.split(",")]
    print(f"looks at {looks} seeds/arm, one-sided alpha {args.alpha}, {args.sims} simulations")
    for d in (float(x) for x in args.d.split(",")):
        r = simulate(d, looks, args.alpha, args.sims)
        singles = ", ".join(f"n={n}: {p:.2f}" for n, p in r["single"].items())
        print(
            f"d={d:.2f}: sequential power {r['power']:.2f} (stops at looks "
            f"{', '.join(f'{s:.2f}' for s in r['stop_share'])}; E[seeds/arm] "
            f"{r['expected_seeds']:.1f}); single look {singles}"
        )
    r = simulate(0.0, looks, args.alpha, args.sims)
    print(f"d=0 (type I error of the design): {r['power']:.3f}; boundaries z "
          f"{', '.join(f'{x:.3f}' for x in r['boundaries'])}, nominal one-sided levels "
          f"{', '.join(f'{x:.4f}' for x in r['levels'])}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
