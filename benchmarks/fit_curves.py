"""The refits' training curves, where each stopped and what each cost (issue 21 item 5).

    python benchmarks/fit_curves.py ~/.cache/confounded-envs/refits/paper \\
        [--out docs/results/refits/paper]

For every fit under DIR (``DIR/<env_id>/<method>.run/``, as ``potentials.fit --out DIR``
leaves it, finished or still running) this reads the per-epoch logs and writes, under
``--out`` (default: DIR):

- ``curves_<method>.png``: one panel per env. Causal fits: phase 2's mean bound per
  epoch in reward units (normalised units while the fit runs: the reward scale is in the
  checkpoint, written at the end), with the epoch where the early stop fired and, on a
  second axis, the relative move over the stop window against its tolerance. CQL and
  T-REX: their losses.
- ``fit_curves.md``: per fit, the epochs run, whether and where the bound plateaued, the
  last mean bound, and the cost (CPU-hours, from the run's ``cost.json``).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from dataclasses import dataclass
from datetime import date
from pathlib import Path
from types import SimpleNamespace

from confounded_envs.provenance import machine
from potentials.causal import bound_in_reward_units, plateaued
from potentials.training import fit_cost

LOSSES = {"cql": ("td_loss", "cql_penalty"), "trex": ("loss",)}


@dataclass
class Fit:
    env_id: str
    method: str
    run: Path
    logs: dict[str, list[dict[str, float]]]  # phase -> rows
    config: dict
    reward_scale: tuple[float, float] | None  # None: the checkpoint is not written yet

    @property
    def finished(self) -> bool:
        return self.reward_scale is not None


def _rows(path: Path) -> list[dict[str, float]]:
    with path.open() as f:
        return [{k: float(v) for k, v in row.items() if v != ""} for row in csv.DictReader(f)]


def read_fits(directory: Path) -> list[Fit]:
    """Every fit's logs, config and (once written) reward scale under ``directory``."""
    fits = []
    for run in sorted(directory.glob("*/*.run")):
        meta_path = run.with_suffix(".json")
        logs_at = max((p.stat().st_mtime for p in run.glob("*.csv")), default=0.0)
        scale = None
        # finished: its checkpoint was written after its last epoch (a fit extended with
        # more epochs since has an older checkpoint: still running)
        if meta_path.is_file() and meta_path.stat().st_mtime >= logs_at:
            norm = json.loads(meta_path.read_text()).get("reward_normalisation") or {}
            scale = (float(norm.get("mean", 0.0)), float(norm.get("std", 1.0)))
        logs = {p.stem: _rows(p) for p in sorted(run.glob("*.csv"))}
        config_path = run / "config.json"
        config = json.loads(config_path.read_text()) if config_path.is_file() else {}
        fits.append(Fit(run.parent.name, run.stem, run, logs, config, scale))
    if not fits:
        raise SystemExit(f"{directory}: no <env_id>/<method>.run/ fit logs")
    return fits


def bound_curve(fit: Fit) -> list[float]:
    """Phase 2's mean bound per epoch, in reward units when the scale is known."""
    gamma = float(fit.config.get("gamma", 0.99))
    rows = fit.logs.get("phase2_value", [])
    if fit.reward_scale is None:
        return [r["mean_value"] for r in rows]
    return [bound_in_reward_units(r["mean_value"], fit.reward_scale, gamma) for r in rows]


def moves(curve: list[float], window: int) -> list[float]:
    """The relative move over ``window`` epochs at each epoch (NaN before a full window),
    for the plot: what :func:`potentials.causal.plateaued` compares with the tolerance."""
    return [
        abs(curve[i] - curve[i - window]) / abs(curve[i - window])
        if i >= window and curve[i - window]
        else math.nan
        for i in range(len(curve))
    ]


def stop_epoch(fit: Fit) -> int | None:
    """The epoch count at which the early stop fired (None: it did not, or is off).

    The stop is checked before each epoch (:func:`potentials.causal.plateaued`, the
    fit's own rule): a finished fit that ran fewer epochs than its ``value_epochs`` and
    whose history meets the rule stopped there.
    """
    rows = fit.logs.get("phase2_value", [])
    epochs = int(fit.config.get("value_epochs", 0))
    if fit.reward_scale is None or len(rows) >= epochs:
        return None
    cfg = SimpleNamespace(
        stop_tolerance=float(fit.config.get("stop_tolerance", 0.0)),
        stop_window=int(fit.config.get("stop_window", 10)),
        gamma=float(fit.config.get("gamma", 0.99)),
    )
    return len(rows) if plateaued(rows, cfg, fit.reward_scale) else None  # type: ignore[arg-type]


def table(fits: list[Fit]) -> str:
    lines = [
        "| env | method | epochs (per phase) | early stop | last mean bound | CPU-hours |",
        "|---|---|---|---|---:|---:|",
    ]
    for f in fits:
        epochs = ", ".join(f"{name} {len(rows)}" for name, rows in f.logs.items())
        cost = fit_cost(f.run)
        hours = (
            "not recorded" if not cost or cost["cpu_hours"] is None else f"{cost['cpu_hours']:.2f}"
        )
        if f.method == "causal":
            curve = bound_curve(f)
            stop = stop_epoch(f)
            stopped = f"at epoch {stop}" if stop else ("no" if f.finished else "running")
            units = "" if f.finished else " (normalised)"
            last = f"{curve[-1]:.2f}{units}" if curve else "-"
        else:
            stopped, last = "-", "-"
        lines.append(f"| `{f.env_id}` | {f.method} | {epochs} | {stopped} | {last} | {hours} |")
    return "\n".join(lines)


def plot(fits: list[Fit], method: str, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mine = [f for f in fits if f.method == method]
    cols = min(3, len(mine))
    rows = math.ceil(len(mine) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), squeeze=False)
    for ax, f in zip(axes.flat, mine, strict=False):
        ax.set_title(f.env_id.removeprefix("Confounded"), fontsize=9)
        ax.set_xlabel("epoch")
        if method == "causal":
            curve = bound_curve(f)
            ax.plot(range(1, len(curve) + 1), curve, color="C0")
            ax.set_ylabel("mean bound" + ("" if f.finished else " (normalised)"), color="C0")
            window = int(f.config.get("stop_window", 10))
            tol = float(f.config.get("stop_tolerance", 0.0))
            if tol > 0:
                twin = ax.twinx()
                twin.semilogy(range(1, len(curve) + 1), moves(curve, window), color="C1", lw=0.8)
                twin.axhline(tol, color="C1", ls="--", lw=0.8)
                twin.set_ylabel(f"move over {window} epochs", color="C1")
            if (stop := stop_epoch(f)) is not None:
                ax.axvline(stop, color="k", ls=":", lw=0.8)
        else:
            rows_ = next(iter(f.logs.values()), [])
            for key in LOSSES.get(method, ()):
                ax.plot([r[key] for r in rows_ if key in r], label=key)
            ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(mine) :]:
        ax.axis("off")
    fig.tight_layout()
    path = out / f"curves_{method}.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("refits", type=Path, help="DIR of potentials.fit --out DIR")
    p.add_argument("--out", type=Path, help="where the PNGs and fit_curves.md go (default: DIR)")
    args = p.parse_args(argv)
    fits = read_fits(args.refits.expanduser())
    out = (args.out or args.refits).expanduser()
    out.mkdir(parents=True, exist_ok=True)
    pngs = [plot(fits, m, out) for m in sorted({f.method for f in fits})]
    cmd = "python benchmarks/fit_curves.py " + " ".join(sys.argv[1:] if argv is None else argv)
    text = (
        f"# Refit curves\n\n`{cmd}` ({machine()}, {date.today()}). Early stop: phase 2 ends "
        "once its mean bound (reward units) moved by at most the tolerance over the window; "
        "CPU-hours summed over the fit's resumes.\n\n"
        + table(fits)
        + "\n\n"
        + "\n".join(f"![{png.stem}]({png.name})" for png in pngs)
        + "\n"
    )
    (out / "fit_curves.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
