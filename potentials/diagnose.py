"""RCIT confounding diagnostics per observation dim: ``python -m potentials.diagnose``.

Which dims should a confounded env hide? Following the paper (sections "Creating
Confounded Environments Through Observation Masking" and "Relation between Conditional
Independence and Performance"), for each dim ``h`` of the base task's full observation
``s`` we run the Randomized Conditional Independence Test (RCIT, Strobl et al. 2019) on
the offline data, with ``x`` the logged action and ``G`` the discounted return-to-go:

``return``      ``s_h ⊥ G | s_-h, x``      the test used to choose masks: a large statistic
                means hiding ``h`` removes information about the value that the rest of
                the observation and the action do not carry (strong confounding);
``policy``      ``s_h ⊥ x | s_-h``         the behaviour policy uses ``s_h``;
``transition``  ``s_h ⊥ s'_-h | x, s_-h``  the dynamics of the visible part depend on it.

Hiding ``h`` makes it a confounder of ``x`` and ``s'`` when both ``policy`` and
``transition`` reject independence. A control row, dim ``-1`` (``noise``), puts an
independent standard-normal column in place of ``s_h`` and conditions on the whole
observation: its statistics are the "no dependence" reference level.

Usage::

    python -m potentials.diagnose --task Hopper-v5 \\
        --dataset confounded/hopper/simple-v1 --dataset confounded/hopper/medium-v1 \\
        --dataset confounded/hopper/expert-v1 [--n 2000] [--seed 0] [--dims all|1,2,3] \\
        [--gamma 0.99] [--out docs/diagnostics/hopper]

writes ``rcit.csv``, ``rcit.json`` and ``rcit.png`` under ``--out`` and prints a
markdown table. The data goes through :func:`potentials.transitions.load_transitions` once;
the full observation is put back together from its visible and hidden parts.

Statistic and p-value are those of causal-learn's RCIT implementation
(``causallearn.utils.RCIT.RCIT.RCIT.compute_pvalue``, which returns both; the
``CIT(data, "rcit")`` wrapper only returns the p-value and only takes scalar X and
Y). That function takes multi-dimensional Y and Z directly, so ``x`` and ``s'_-h`` are
tested jointly, without per-column tests or a Bonferroni correction. The statistic is
``n * ||C_xy|z||_F^2`` on random Fourier features: it grows with ``n``, so compare
statistics only between rows of one run (same ``--n``).
"""

from __future__ import annotations

import argparse
import csv
import json
import shlex
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from confounded_envs.errors import UserError, run_cli
from confounded_envs.registration import register_confounded
from confounded_envs.registry import package_registry
from potentials.transitions import Transitions, load_transitions

__all__ = [
    "TESTS",
    "TEST_FORMULAS",
    "NOISE_DIM",
    "DiagnosticRow",
    "full_observations",
    "rcit",
    "diagnose",
    "format_table",
    "write_outputs",
    "main",
]

TESTS: tuple[str, ...] = ("return", "policy", "transition")
TEST_FORMULAS: dict[str, str] = {
    "return": "s_h ⊥ G | s_-h, x",
    "policy": "s_h ⊥ x | s_-h",
    "transition": "s_h ⊥ s'_-h | x, s_-h",
}
NOISE_DIM = -1


@dataclass(frozen=True)
class DiagnosticRow:
    """One RCIT result: observation dim ``dim`` (``-1``: noise control) under ``test``."""

    dim: int
    test: str
    statistic: float
    p_value: float
    z_score: float
    n: int
    label: str = ""


@dataclass(frozen=True)
class _Sample:
    """The subsampled, full-observation arrays every test draws from."""

    obs: np.ndarray  # (n, obs_dim) s
    next_obs: np.ndarray  # (n, obs_dim) s'
    actions: np.ndarray  # (n, act_dim) x
    rtg: np.ndarray  # (n, 1) G
    noise: np.ndarray  # (n, 1) independent N(0, 1), the control's s_h


def full_observations(tr: Transitions) -> tuple[np.ndarray, np.ndarray]:
    """(obs, next_obs) of the base task's full observation, rebuilt from any mask's split."""
    obs_dim = tr.obs.shape[1] + tr.hidden_obs.shape[1]
    hidden = np.asarray(tr.mask, dtype=np.intp)
    visible = np.setdiff1d(np.arange(obs_dim, dtype=np.intp), hidden)
    out = []
    for vis, hid in ((tr.obs, tr.hidden_obs), (tr.next_obs, tr.next_hidden_obs)):
        full = np.empty((len(tr), obs_dim), dtype=np.float64)
        full[:, visible] = vis
        full[:, hidden] = hid
        out.append(full)
    return out[0], out[1]


def _sample(tr: Transitions, n: int, gamma: float, seed: int) -> _Sample:
    # Return-to-go is computed on whole episodes before subsampling rows.
    obs, next_obs = full_observations(tr)
    rtg = tr.returns_to_go(gamma)
    rng = np.random.default_rng(seed)
    rows = np.sort(rng.choice(len(tr), size=min(n, len(tr)), replace=False))
    return _Sample(
        obs=obs[rows],
        next_obs=next_obs[rows],
        actions=tr.actions[rows].astype(np.float64),
        rtg=rtg[rows, None],
        noise=rng.standard_normal((rows.size, 1)),
    )


def _standardise(a: np.ndarray) -> np.ndarray:
    """Zero-mean unit-variance columns; constant columns are dropped (RCIT divides by std)."""
    a = np.asarray(a, dtype=np.float64).reshape(len(a), -1)
    std = a.std(axis=0, ddof=1) if len(a) > 1 else np.zeros(a.shape[1])
    keep = std > 1e-12 * np.maximum(1.0, np.abs(a).max(axis=0, initial=0.0))
    return (a[:, keep] - a[:, keep].mean(axis=0)) / std[keep]


@contextmanager
def _global_seed(seed: int) -> Iterator[None]:
    # causal-learn's RCIT draws its random features from NumPy's global RNG; seed it for
    # reproducible rows and restore it so callers' random streams are untouched.
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def rcit(
    x: np.ndarray, y: np.ndarray, z: np.ndarray, seed: int = 0, repeats: int = 1
) -> tuple[float, float, float]:
    """RCIT of ``x ⊥ y | z`` (each (n, d) or (n,)); returns (statistic, p-value, z-score).

    Columns are standardised and constant ones dropped; an empty ``z`` falls back to the
    unconditional RIT. The z-score is the statistic standardised by its null distribution
    (``sum_i l_i chi2_1`` with the eigenvalues ``l_i`` RCIT computes): about 0 under
    independence, comparable between dims and tests, and it does not saturate where the
    p-value reaches 0. With ``repeats > 1`` all three are medians over independent draws
    of the random Fourier features (one draw's statistic varies by a factor ~3). NaNs
    when ``x`` or ``y`` has no varying column (nothing to test).
    """
    from causallearn.utils.RCIT.RCIT import RCIT, RIT

    x, y, z = _standardise(x), _standardise(y), _standardise(z)
    if x.shape[1] == 0 or y.shape[1] == 0 or len(x) < 10:
        return float("nan"), float("nan"), float("nan")
    draws = []
    for r in range(repeats):
        with _global_seed(_derive_seed(seed, r)), _null_recorder() as null:
            if z.shape[1] == 0:
                p, stat = RIT().compute_pvalue(x, y)
            else:
                p, stat = RCIT().compute_pvalue(x, y, z)
        draws.append((stat, p, _z_score(stat, null.get("eig"))))
    stat, p, score = np.median(np.asarray(draws, dtype=np.float64), axis=0)
    return float(stat), float(p), float(score)


def _z_score(stat: float, eig: np.ndarray | None) -> float:
    # Null: stat ~ sum_i l_i chi2_1, mean sum(l), variance 2 sum(l^2).
    if eig is None or eig.size == 0:
        return float("nan")
    return float((stat - eig.sum()) / np.sqrt(2.0 * np.sum(eig**2)))


@contextmanager
def _null_recorder() -> Iterator[dict[str, np.ndarray]]:
    """Record the null eigenvalues causal-learn passes to its p-value approximations.

    causal-learn returns only (p, statistic); the eigenvalues of the null distribution
    are the first argument of the ``lpb4``/``hbe`` calls in its RCIT module, so those
    names are wrapped for the duration of one call and restored afterwards.
    """
    import causallearn.utils.RCIT.RCIT as module

    seen: dict[str, np.ndarray] = {}
    originals = {name: getattr(module, name) for name in ("lpb4", "hbe", "sw")}

    def wrap(fn):
        def recorded(eig, *args, **kwargs):
            seen["eig"] = np.asarray(eig, dtype=np.float64)
            return fn(eig, *args, **kwargs)

        return recorded

    for name, fn in originals.items():
        setattr(module, name, wrap(fn))
    try:
        yield seen
    finally:
        for name, fn in originals.items():
            setattr(module, name, fn)


def _derive_seed(*keys: int) -> int:
    """A 32-bit seed from integer keys (np.random.seed needs one below 2**32)."""
    return int(np.random.SeedSequence([k % 2**32 for k in keys]).generate_state(1)[0])


def _test_arrays(s: _Sample, dim: int, test: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X, Y, Z) of ``test`` for ``dim``; the noise control conditions on the full obs."""
    if dim == NOISE_DIM:
        s_h, rest, next_rest = s.noise, s.obs, s.next_obs
    else:
        s_h = s.obs[:, [dim]]
        rest = np.delete(s.obs, dim, axis=1)
        next_rest = np.delete(s.next_obs, dim, axis=1)
    if test == "return":
        return s_h, s.rtg, np.hstack([rest, s.actions])
    if test == "policy":
        return s_h, s.actions, rest
    if test == "transition":
        return s_h, next_rest, np.hstack([s.actions, rest])
    raise ValueError(f"unknown test {test!r}; choose from {', '.join(TESTS)}.")


def _labels(base_id: str) -> dict[int, str]:
    """Names of single dims from the registry's mask descriptions (e.g. Hopper's '2')."""
    task = package_registry().task(base_id)
    masks = task.masks if task is not None else {}
    return {dims[0]: name for dims, name in masks.items() if len(dims) == 1}


def _load(data: Transitions | Sequence[str], base_id: str | None) -> Transitions:
    if isinstance(data, Transitions):
        if base_id is not None and base_id != data.base_id:
            raise UserError(
                f"transitions are for {data.base_id}, not {base_id}; pass base_id="
                f"{data.base_id!r} or leave it out."
            )
        return data
    if base_id is None:
        raise UserError("base_id (e.g. 'Hopper-v5') is needed to load dataset IDs.")
    # Any single-dim mask works: full_observations() puts the two parts back together.
    return load_transitions(list(data), register_confounded(base_id, [0]))


def diagnose(
    data: Transitions | Sequence[str],
    base_id: str | None = None,
    dims: Sequence[int] | None = None,
    n: int = 2000,
    seed: int = 0,
    gamma: float = 0.99,
    tests: Sequence[str] = TESTS,
    repeats: int = 5,
    progress: bool = True,
) -> list[DiagnosticRow]:
    """RCIT rows for each dim in ``dims`` (default: all) and test, then the noise control.

    Args:
        data: transitions of the base task (any mask; the full observation is rebuilt),
            or Minari dataset IDs loaded through :func:`potentials.transitions.load_transitions`.
        base_id: the base task, e.g. ``Hopper-v5``; required with dataset IDs.
        dims: observation dims to test (0-based, full observation).
        n: rows subsampled (seeded, the same rows for every dim and test).
        seed: seeds the subsample, the noise column and RCIT's random features.
        gamma: discount of the return-to-go.
        tests: a subset of :data:`TESTS`.
        repeats: RCIT draws per row; statistic and p-value are their medians.
        progress: show a tqdm bar over dims.
    """
    tr = _load(data, base_id)
    sample = _sample(tr, n, gamma, seed)
    obs_dim = sample.obs.shape[1]
    dims = list(range(obs_dim)) if dims is None else [int(d) for d in dims]
    if bad := [d for d in dims if not 0 <= d < obs_dim]:
        raise UserError(f"dims {bad} outside 0..{obs_dim - 1} ({tr.base_id} has {obs_dim}).")
    if unknown := [t for t in tests if t not in TESTS]:
        raise UserError(f"unknown tests {unknown}; choose from {', '.join(TESTS)}.")
    if repeats < 1:
        raise UserError(f"repeats must be at least 1, got {repeats}.")
    labels = {**_labels(tr.base_id), NOISE_DIM: "noise control"}
    rows = []
    for dim in _progress([*dims, NOISE_DIM], progress):
        for test in tests:
            # A seed per (dim, test), so a row does not change when other dims are selected.
            key = _derive_seed(seed, dim + 1, TESTS.index(test))
            stat, p, score = rcit(*_test_arrays(sample, dim, test), seed=key, repeats=repeats)
            rows.append(
                DiagnosticRow(dim, test, stat, p, score, len(sample.rtg), labels.get(dim, ""))
            )
    return rows


def _progress(items: list[int], enabled: bool) -> Iterator[int]:
    if not enabled:
        yield from items
        return
    from tqdm import tqdm

    yield from tqdm(items, desc="RCIT per dim", unit="dim", file=sys.stderr)


def _by_dim(rows: Sequence[DiagnosticRow]) -> dict[int, dict[str, DiagnosticRow]]:
    out: dict[int, dict[str, DiagnosticRow]] = {}
    for r in rows:
        out.setdefault(r.dim, {})[r.test] = r
    return out


def format_table(rows: Sequence[DiagnosticRow]) -> str:
    """Markdown table: per dim, statistic, p-value and z-score of each test, and the
    ``return`` statistic as a multiple of the noise control's (``return x noise``)."""
    table = _by_dim(rows)
    tests = [t for t in TESTS if any(t in v for v in table.values())]
    noise = table.get(NOISE_DIM, {}).get("return")
    scale = noise.statistic if "return" in tests and noise is not None else 0.0
    ratio = scale > 0
    head = ["dim", "name"] + [f"{t} {c}" for t in tests for c in ("stat", "p", "z")]
    head += ["return x noise"] if ratio else []
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for dim, by_test in table.items():
        first = next(iter(by_test.values()))
        cells = ["noise" if dim == NOISE_DIM else str(dim), first.label]
        for t in tests:
            r = by_test.get(t)
            cells += (
                [f"{r.statistic:.3g}", f"{r.p_value:.2g}", f"{r.z_score:.1f}"]
                if r
                else ["", "", ""]
            )
        if ratio:
            ret = by_test.get("return")  # a dim may lack it when rows were filtered
            cells.append(f"{ret.statistic / scale:.1f}" if ret else "")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _plot(rows: Sequence[DiagnosticRow], path: Path, title: str) -> None:
    """Per test (column): bars of the statistic (top, log scale) and z-score (bottom) per
    dim; the noise control is red, with a dashed line at its level."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = _by_dim(rows)
    tests = [t for t in TESTS if any(t in v for v in table.values())]
    fig, axes = plt.subplots(2, len(tests), figsize=(4.5 * len(tests), 6.4), squeeze=False)
    for col, test in enumerate(tests):
        dims = [d for d in table if test in table[d]]
        colours = ["tab:red" if d == NOISE_DIM else "tab:blue" for d in dims]
        values = {
            "statistic": [max(table[d][test].statistic, 1e-3) for d in dims],
            "z_score": [table[d][test].z_score for d in dims],
        }
        for ax, (field, vals) in zip(axes[:, col], values.items(), strict=True):
            ax.bar([str(d) for d in dims], vals, color=colours)
            if NOISE_DIM in dims:
                ax.axhline(
                    vals[dims.index(NOISE_DIM)],
                    color="tab:red",
                    ls="--",
                    lw=1,
                    label="noise control (dim -1)",
                )
                ax.legend(fontsize=8)
            ax.set_xlabel("observation dim h")
            ax.set_ylabel("RCIT statistic" if field == "statistic" else "z-score")
        # Statistics span orders of magnitude between dims.
        axes[0, col].set_yscale("log")
        axes[0, col].set_title(TEST_FORMULAS[test], fontsize=10)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _json_row(row: DiagnosticRow) -> dict:
    # NaN is not JSON; untestable (constant) columns get null.
    return {k: None if isinstance(v, float) and np.isnan(v) else v for k, v in asdict(row).items()}


def write_outputs(
    rows: Sequence[DiagnosticRow], out_dir: str | Path, meta: dict | None = None
) -> dict[str, Path]:
    """Write ``rcit.csv``, ``rcit.json`` (``meta`` + rows) and ``rcit.png``; their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {k: out / f"rcit.{k}" for k in ("csv", "json", "png")}
    fields = list(DiagnosticRow.__dataclass_fields__)
    with paths["csv"].open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(asdict(r) for r in rows)
    meta = dict(meta or {})
    doc = {**meta, "tests": TEST_FORMULAS, "rows": [_json_row(r) for r in rows]}
    paths["json"].write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    _plot(rows, paths["png"], f"RCIT per dim: {meta.get('task', '')}, n={meta.get('n', '')}")
    return paths


def _parse_dims(text: str) -> list[int] | None:
    if text.strip().lower() == "all":
        return None
    try:
        return [int(d) for d in text.split(",") if d.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--dims: 'all' or e.g. '0,1,2', not {text!r}") from None


def _default_out(task: str) -> Path:
    entry = package_registry().task(task)
    name = entry.name if entry is not None else task.split("-")[0].lower()
    return Path("docs/diagnostics") / name


PROG = "python -m potentials.diagnose"


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI: a user mistake is one ``error:`` line and exit 2, a bug a traceback."""
    return run_cli(lambda: _main(argv), PROG, resumable=False)


def _main(argv: Sequence[str] | None) -> int:
    p = argparse.ArgumentParser(
        prog=PROG,
        description="RCIT confounding diagnostics for each observation dim of a task.",
    )
    p.add_argument("--task", required=True, help="base task, e.g. Hopper-v5")
    p.add_argument(
        "--dataset",
        action="append",
        required=True,
        help="Minari dataset ID (repeat to pool several levels)",
    )
    p.add_argument("--n", type=int, default=2000, help="rows subsampled (default 2000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--dims", type=_parse_dims, default=None, help="'all' or e.g. '1,2,3'")
    p.add_argument("--gamma", type=float, default=0.99, help="discount of the return-to-go")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default docs/diagnostics/<task name>)",
    )
    p.add_argument(
        "--repeats",
        type=int,
        default=5,
        help="RCIT random-feature draws per row, medians reported (default 5)",
    )
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    rows = diagnose(
        args.dataset,
        args.task,
        dims=args.dims,
        n=args.n,
        seed=args.seed,
        gamma=args.gamma,
        repeats=args.repeats,
        progress=not args.no_progress,
    )
    meta = {
        "task": args.task,
        "datasets": args.dataset,
        "n": rows[0].n if rows else 0,
        "seed": args.seed,
        "gamma": args.gamma,
        "repeats": args.repeats,
        "command": f"{PROG} " + shlex.join(sys.argv[1:] if argv is None else list(argv)),
    }
    paths = write_outputs(rows, args.out or _default_out(args.task), meta)
    print(format_table(rows))
    print("wrote " + ", ".join(str(v) for v in paths.values()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
