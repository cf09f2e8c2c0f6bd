"""``python -m potentials.checkpoint_report``: the table of registered checkpoints.

    python -m potentials.checkpoint_report [--registry FILE] [--out docs/checkpoints.md]

Everything comes from each checkpoint's JSON metadata (written by
``potentials.fit``): datasets, epochs, final losses, the mean potential and the
mean normalised discounted return-to-go per dataset, the share of states whose
potential is at least the return-to-go, and the command that made it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from confounded_envs.checkpoints import checkpoint_paths
from confounded_envs.registry import load_registry, package_registry

EPOCH_KEYS = ("model_epochs", "value_epochs", "epochs")


def _fmt_losses(final: dict) -> str:
    parts = []
    for phase, row in final.items():
        vals = ", ".join(f"{k} {v:.3g}" for k, v in row.items() if k != "epoch")
        parts.append(f"{phase}: {vals}")
    return "; ".join(parts)


def _metadata(entry) -> dict:
    return json.loads(checkpoint_paths(entry.path)[1].read_text())


def rows(registry) -> list[str]:
    out = []
    for (env_id, method), entry in sorted(registry.checkpoints.items()):
        meta = _metadata(entry)
        hp, metrics = meta["hyperparameters"], meta.get("metrics", {})
        ev = metrics.get("evaluation", {})
        epochs = " + ".join(str(hp[k]) for k in EPOCH_KEYS if k in hp)
        levels = "<br>".join(
            f"{ds.split('/')[-1]}: {m['mean_potential']:.2f} vs {m['mean_rtg']:.2f} "
            f"({100 * m['share_potential_ge_rtg']:.0f}%)"
            for ds, m in ev.get("per_dataset", {}).items()
        )
        size = entry.path.stat().st_size // 1024
        out.append(
            f"| `{env_id}` | {method} | {metrics.get('n_transitions', '?'):,} | {epochs} | "
            f"{_fmt_losses(metrics.get('final', {}))} | {levels} | "
            f"{100 * ev.get('share_potential_ge_rtg', float('nan')):.0f}% | {size} KiB | "
            f"`{entry.sha256[:12]}` |"
        )
    return out


LEVELS = ("simple", "medium", "expert")


def causal_summary(registry) -> list[str]:
    """One line per causal checkpoint: bound share and mean potential per dataset level."""
    out = [
        "| env | potential >= return-to-go | mean potential: simple / medium / expert "
        "| mean return-to-go: simple / medium / expert | ceiling b / (1 - gamma) "
        "| expert above simple | phi_mean |",
        "|---|---:|---|---|---:|---|---:|",
    ]
    for (env_id, method), entry in sorted(registry.checkpoints.items()):
        if method != "causal":
            continue
        meta = _metadata(entry)
        ev, clip = meta["metrics"]["evaluation"], meta["network"].get("clip", [float("nan")] * 2)
        level = {ds.split("/")[-1].split("-")[0]: m for ds, m in ev["per_dataset"].items()}
        if not set(LEVELS) <= set(level):
            continue
        pot = [level[lv]["mean_potential"] for lv in LEVELS]
        rtg = [level[lv]["mean_rtg"] for lv in LEVELS]
        phi_mean = meta.get("phi_mean")
        phi = "not recorded" if phi_mean is None else f"{phi_mean:.1f}"
        out.append(
            f"| `{env_id}` | {100 * ev['share_potential_ge_rtg']:.1f}% | "
            f"{' / '.join(f'{v:.1f}' for v in pot)} | {' / '.join(f'{v:.1f}' for v in rtg)} | "
            f"{clip[1]:.1f} | {'yes' if pot[2] > pot[0] else 'no'} | {phi} |"
        )
    return out


def commands(registry) -> list[str]:
    out = []
    for (env_id, method), entry in sorted(registry.checkpoints.items()):
        meta = _metadata(entry)
        out.append(f"- `{env_id}` {method}: `{meta.get('metrics', {}).get('command')}`")
    return out


PREAMBLE = """# Packaged potentials

Made by `scripts/pretrain_potentials.py` (the `potentials.fit` commands are listed
below) on the datasets of `docs/datasets.md`, on the project's 2-core CPU machine,
and regenerated from the checkpoints' own metadata by
`python -m potentials.checkpoint_report --out docs/checkpoints.md`.

**Budgets are smaller than the paper's** (its 50 + 200 causal epochs on 3M transitions
are ~600k gradient steps; CQL ~1M steps); the `epochs` column and each checkpoint's
JSON (`hyperparameters`) say which one made it:

- `small` (`ConfoundedHopper-v5-mask2`, the headline setting): causal 10 + 40 epochs
  (~12k value gradient steps on ~300k transitions), CQL 10 epochs, T-REX 20 epochs.
- `fast` (the other 15 IDs, all fitted in one 3-hour session on 2 cores): causal
  6 + 12 epochs, CQL **1 epoch** (~300 gradient steps: a weak baseline, refit with
  `--budget small` or `paper` before relying on it), T-REX 20 epochs. The mask2 bound
  had reached its plateau by value epoch 8 of 40, which is why 12 keep it.

Both move the causal bound's target networks at tau 0.05 every step instead of the
paper's 0.005 every 3 steps, so that the bound converges in that many steps (~600
target time constants against the paper's ~1000; with the paper's rate the bound was
still rising linearly after 40 epochs and lay above the return-to-go on only 60% of the
states).

**Ranking of levels.** An upper bound need not rank expert states above simple ones:
Algorithm 1 credits the actions the behaviour policy did not take with the best reward
`b`, weighted by how little likelier the taken action was than the alternatives it
draws from the behaviour policy, so states where that policy was unsure (the simple
level's, typically) get a looser, higher bound. The
causal table below says, per ID, whether the expert states' mean bound is above the
simple ones', and gives the ceiling `b / (1 - gamma)` (the bound of a state where the
behaviour policy's action had no weight; the potential is clipped to it): a bound
near its ceiling on every level (HalfCheetah's and Ant's here) carries little information
beyond it: there the taken actions are not much likelier than the alternatives.

Columns: potentials and returns-to-go are in normalised-reward units (rewards
standardised with the data's mean and std, gamma 0.99). For the causal bound the share
of states whose potential is at least the discounted return-to-go should be close to
100% (it is an upper bound); for CQL (a conservative value) and T-REX (a learned
reward, not a value) the share is reported but has no target.

"""


def report(registry) -> str:
    head = [
        "| env | method | transitions | epochs | final losses | per dataset: mean potential "
        "vs mean return-to-go (share of states with potential >= return-to-go) | "
        "share overall | size | sha256 |",
        "|---|---|---:|---|---|---|---:|---:|---|",
    ]
    body = (
        ["## Causal bounds", ""]
        + causal_summary(registry)
        + ["", "## All checkpoints", ""]
        + head
        + rows(registry)
        + ["", "Commands:", ""]
        + commands(registry)
    )
    return PREAMBLE + "\n".join(body) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--registry", type=Path, default=None, help="default: the package's")
    p.add_argument("--out", type=Path, default=None, help="write the markdown table here")
    args = p.parse_args(argv)
    reg = load_registry(args.registry) if args.registry else package_registry()
    text = report(reg)
    print(text)
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
