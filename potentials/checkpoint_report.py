"""``python -m potentials.checkpoint_report``: the table of registered checkpoints.

    python -m potentials.checkpoint_report [--registry FILE] [--data auto|minari|sample|none]
        [--out docs/checkpoints.md]

The metadata columns come from each checkpoint's JSON (written by ``potentials.fit``):
datasets, epochs, final losses, the mean potential and the mean normalised discounted
return-to-go per dataset, the share of states whose potential is at least the
return-to-go, a causal fit's record of ``p``, and the command that made it. The
informativeness columns (:mod:`potentials.informativeness`) are computed on the
checkpoint's data (:mod:`potentials.evaluation_data`; ``--data``); without data they say
"no data". ``docs/checkpoints.md`` is this report on the committed samples.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from confounded_envs.argparsing import DefaultsHelpFormatter, OneLineErrorParser
from confounded_envs.checkpoints import checkpoint_paths
from confounded_envs.errors import run_cli
from confounded_envs.registry import (
    PACKAGE_DIR,
    CheckpointEntry,
    Registry,
    load_registry,
    package_registry,
)
from potentials.evaluation_data import DATA_MODES, MAX_STATES, eval_data
from potentials.hyperparams import argtype
from potentials.informativeness import (
    AWAY_STEPS,
    INFORMATIVE_SPEARMAN,
    INFORMATIVE_TIGHTNESS,
    TRIVIAL_SPEARMAN,
    TRIVIAL_TIGHTNESS,
    Informativeness,
    Verdict,
    informativeness,
    verdict,
)

PROG = "python -m potentials.checkpoint_report"
DOC_COMMAND = f"{PROG} --data sample --out docs/checkpoints.md"
DOC_MACHINE = "a 2-core AMD EPYC VM on 2026-12-17"  # where and when the doc was made
NOT_VALUES = {"trex": "a learned reward"}  # potentials with no ceiling (no tightness)
NO_DATA = "no data"

EPOCH_KEYS = ("model_epochs", "value_epochs", "epochs")


def _fmt_losses(final: dict) -> str:
    parts = []
    for phase, row in final.items():
        vals = ", ".join(f"{k} {v:.3g}" for k, v in row.items() if k != "epoch")
        parts.append(f"{phase}: {vals}")
    return "; ".join(parts)


def _metadata(entry: CheckpointEntry) -> dict[str, Any]:
    return json.loads(checkpoint_paths(entry.path)[1].read_text())


def rows(registry) -> list[str]:
    out = []
    for (env_id, method), entry in sorted(registry.checkpoints.items()):
        meta = _metadata(entry)
        hp, metrics = meta["hyperparameters"], meta.get("metrics", {})
        ev = metrics.get("evaluation", {})
        epochs = " + ".join(str(hp[k]) for k in EPOCH_KEYS if k in hp)
        ran = metrics.get("final", {}).get("phase2_value", {}).get("epoch")
        if ran is not None and ran + 1 < hp.get("value_epochs", 0):  # an early stop
            epochs += f" (stopped at {int(ran) + 1})"
        levels = "<br>".join(
            f"{ds.split('/')[-1]}: {m['mean_potential']:.2f} vs {m['mean_rtg']:.2f} "
            f"({100 * m['share_potential_ge_rtg']:.0f}%)"
            for ds, m in ev.get("per_dataset", {}).items()
        )
        size, n = entry.path.stat().st_size // 1024, metrics.get("n_transitions", "?")
        out.append(
            f"| `{env_id}` | {method} | {_num(n, ',')} | {epochs} | "
            f"{_fmt_losses(metrics.get('final', {}))} | {levels} | "
            f"{100 * ev.get('share_potential_ge_rtg', float('nan')):.0f}% | {size} KiB | "
            f"`{entry.sha256[:12]}` |"
        )
    return out


@dataclass(frozen=True)
class Measured:
    """One checkpoint's informativeness: its metadata part and, with data, its statistics."""

    env_id: str
    method: str
    ceiling: float | None
    propensity: dict[str, Any] | None
    data_label: str | None = None
    stats: Informativeness | None = None

    @property
    def verdict(self) -> Verdict | None:
        """The rule's verdict of an upper bound (a causal fit); None without data."""
        if self.method != "causal" or self.stats is None or self.stats.tightness is None:
            return None
        return verdict(self.stats.spearman_away, self.stats.tightness)


def ceiling_of(registry: Registry, env_id: str, method: str) -> float | None:
    """``b / (1 - gamma)`` of a checkpoint: a causal fit's value clip; for another value
    potential, that of the ID's causal fit on the same data, rewards and gamma; else None."""
    if method in NOT_VALUES or (env_id, "causal") not in registry.checkpoints:
        return None
    meta = _metadata(registry.checkpoints[(env_id, method)])
    ref = _metadata(registry.checkpoints[(env_id, "causal")])
    if sorted(meta["datasets"]) != sorted(ref["datasets"]) or any(
        meta[k] != ref[k] for k in ("reward_normalisation", "gamma")
    ):
        return None
    clip = ref["network"].get("clip")
    return float(clip[1]) if clip else None


def measure(
    registry: Registry,
    env_id: str,
    method: str,
    data: str,
    max_states: int = MAX_STATES,
    cache: dict | None = None,
) -> Measured:
    """The informativeness row of ``(env_id, method)`` on its data under ``data``
    (``cache``: see :func:`potentials.evaluation_data.eval_data`)."""
    from confounded_envs.checkpoints import load_checkpoint
    from confounded_envs.potential import MLPPotential
    from potentials.evaluation_data import potential_values

    entry = registry.checkpoints[(env_id, method)]
    meta = _metadata(entry)
    row = Measured(
        env_id,
        method,
        ceiling_of(registry, env_id, method),
        meta.get("metrics", {}).get("propensity"),
    )
    if data == "none":
        return row
    ckpt = load_checkpoint(entry.path, sha256=entry.sha256, metadata_sha256=entry.metadata_sha256)
    found = eval_data(ckpt.metadata, data, max_states, cache)
    if found is None:
        return row
    phi = potential_values(MLPPotential(ckpt), found.obs)
    stats = informativeness(phi, found.rtg, row.ceiling, found.steps_to_termination)
    label = f"{found.kind}: {stats.n_states:,} ({stats.n_away:,})"
    return Measured(row.env_id, method, row.ceiling, row.propensity, label, stats)


def _num(x: float | str | None, fmt: str) -> str:
    """A number in ``fmt``; "n/a" for None, "undefined" for NaN, a string as it is."""
    if x is None or isinstance(x, str):
        return x or "n/a"
    return "undefined" if math.isnan(x) else format(x, fmt)


def _propensity_cells(m: Measured) -> list[str]:
    if m.method != "causal":
        return ["", ""]
    if m.propensity is None:
        return ["not recorded", "not recorded"]
    q, c = m.propensity["quantiles"], m.propensity["share_at_clamp"]
    quantiles = " / ".join(f"{q[k]:.2f}" for k in ("0.05", "0.5", "0.95"))
    rule = m.propensity.get("rule", "paper")  # fits before the option: the paper's rule
    if rule != "paper":  # no log density is clamped (CausalConfig.propensity)
        return [f"{rule}: {quantiles}", "n/a"]
    pct = {k: f"{100 * v:.1f}%" for k, v in c.items()}
    # a record without the key is a fit from before the option, which clamped each one
    mean = m.propensity.get("alternatives_clamp", "each") == "mean"
    return [
        quantiles,
        f"{pct['taken_at_min']} / {pct['taken_at_max']}; {'their mean ' if mean else ''}"
        f"{pct['alternatives_at_min']} / {pct['alternatives_at_max']}",
    ]


def _table(measured: list[Measured]) -> list[str]:
    out = [
        "| env | method | data: states (away from falls) | ceiling | tightness | spread "
        "away | Spearman all | Spearman away | verdict | p: 5% / 50% / 95% | log densities "
        "at the clamps: taken low / high; alternatives low / high |",
        "|---|---|---|---:|---:|---:|---:|---:|---|---|---|",
    ]
    for m in measured:
        if m.stats is None:
            label, cells = NO_DATA, [NO_DATA] * 5
        else:
            st, label = m.stats, m.data_label or ""
            cells = [
                _num(st.tightness, ".3f"),
                _num(st.spread, ".3f"),
                _num(st.spearman, "+.2f"),
                _num(st.spearman_away, "+.2f"),
                m.verdict or "n/a",
            ]
        ceiling = f"none: {NOT_VALUES[m.method]}" if m.method in NOT_VALUES else m.ceiling
        row = [f"`{m.env_id}`", m.method, label, _num(ceiling, ".1f"), *cells]
        out.append("| " + " | ".join(row + _propensity_cells(m)) + " |")
    return out


def _verdicts(measured: list[Measured]) -> list[str]:
    """One line per ID: its causal bound's verdict, then a count of each."""
    lines, counts = [], dict.fromkeys(("informative", "weak", "near-trivial", NO_DATA), 0)
    for env_id in sorted({m.env_id for m in measured}):
        causal = [m for m in measured if m.env_id == env_id and m.method == "causal"]
        if not causal:
            lines.append(f"- `{env_id}`: no causal potential")
            continue
        m = causal[0]
        v = m.verdict or NO_DATA
        counts[v] += 1
        why = (
            ""
            if m.stats is None or m.stats.tightness is None
            else f" (Spearman away from falls {_num(m.stats.spearman_away, '+.2f')}, "
            f"tightness {m.stats.tightness:.3f})"
        )
        lines.append(f"- `{env_id}`: **{v}**{why}")
    summary = ", ".join(f"{n} {v}" for v, n in counts.items() if n or v != NO_DATA)
    return [f"Verdicts of the causal bounds: {summary}.", "", *lines]


DATA_TEXT = {
    "sample": "the committed samples (`tests/data/<task>_sample.npz`: 5000 seeded states of "
    "the pooled simple, medium and expert datasets, 2000 for Ant)",
    "minari": "the fitting datasets in the local Minari directory (at most {max_states:,} "
    "seeded states each)",
    "auto": "each checkpoint's fitting datasets where they are local, else the committed "
    "sample (the data column says which)",
    "none": 'no data (`--data none`): the data columns say "no data"',
}


INTRO = """## Informativeness

How much each potential says beyond its ceiling `b / (1 - gamma)`, on {data}.{made}
`G` is the discounted return-to-go of the normalised rewards, in the potential's units.

- **tightness**: the mean over states of `(phi - G) / (ceiling - G)`: 0 where the potential
  is the return-to-go, 1 where it is the ceiling (negative below the return-to-go);
- **spread away**: `std(phi) / ceiling` over the states at least {away} steps from a
  termination ("away from falls");
- **Spearman**: the rank correlation of `phi` and `G`, over all states and away from falls;
- **p** (causal fits): quantiles of the taken action's relative density and the share of its
  log densities at each clamp (fits made before it was recorded: "not recorded"; a fit with
  `--propensity box` shows "box:" and its box masses, and clamps nothing). The
  alternatives' shares count every alternative's log density, or "their mean" a state for
  fits with `--alternatives-clamp mean` (the authors' order, the default since 2026-12-25).

Rule (`potentials/informativeness.py`): *informative* if Spearman away from falls >=
{inf_rho} and tightness <= {inf_tight}; *near-trivial* if Spearman away from falls < {triv_rho}
(or undefined: a constant potential) or tightness > {triv_tight}; *weak* otherwise. An ID's
verdict is its causal bound's, as the rule reads tightness as an upper bound's; CQL's value
lies below the return-to-go (negative tightness) and T-REX's potential is a learned reward
with no ceiling, so for them read the Spearman columns. The return-to-go is not bootstrapped
at a time-limit cut, so within a few hundred steps of one it undercounts the value (the
bound looks looser there); the committed samples do not record which episode ends are
falls, so on them every end counts as one.
"""


def measure_all(registry: Registry, data: str, max_states: int = MAX_STATES) -> list[Measured]:
    """Every checkpoint's :class:`Measured`, in (env ID, method) order; data loaded once."""
    cache: dict = {}
    return [
        measure(registry, e, m, data, max_states, cache) for e, m in sorted(registry.checkpoints)
    ]


def informativeness_section(
    registry: Registry, data: str, max_states: int, measured: list[Measured] | None = None
) -> list[str]:
    """The verdict per ID and the table, on ``data`` (:data:`DATA_MODES`)."""
    if measured is None:
        measured = measure_all(registry, data, max_states)
    intro = INTRO.format(
        data=DATA_TEXT[data].format(max_states=max_states),
        made=f"\nMade by `{DOC_COMMAND}` on {DOC_MACHINE}." if data == "sample" else "",
        away=AWAY_STEPS,
        inf_rho=INFORMATIVE_SPEARMAN,
        inf_tight=INFORMATIVE_TIGHTNESS,
        triv_rho=TRIVIAL_SPEARMAN,
        triv_tight=TRIVIAL_TIGHTNESS,
    )
    return [*intro.splitlines(), "", *_verdicts(measured), "", *_table(measured)]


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
        ev = meta.get("metrics", {}).get("evaluation", {})  # none in a hand-made checkpoint
        clip = meta["network"].get("clip", [float("nan")] * 2)
        level = {ds.split("/")[-1].split("-")[0]: m for ds, m in ev.get("per_dataset", {}).items()}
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


# The commands are each checkpoint's hash-protected record, so they keep the folder the
# fits wrote to then; the note tells a reader copying one where the package's are now.
COMMANDS_NOTE = (
    "As each checkpoint's metadata recorded them when it was fitted. The package's "
    "potentials then lived in `confounded_envs/checkpoints/`; they are now in "
    "`confounded_envs/pretrained/`, where `scripts/pretrain_potentials.py` writes by "
    "default: to refit one into the package, use that script with `--register` (a file "
    "written there by hand no longer matches the sha256 in `registry.yaml`, and loading "
    "it fails until `python scripts/pretrain_potentials.py --register` records the new "
    "hashes)."
)

PREAMBLE = """# Packaged potentials

Made by `scripts/pretrain_potentials.py` (the `potentials.fit` commands are listed
below) on the datasets of `docs/datasets.md`, on the project's 2-core CPU machine,
and regenerated from the checkpoints' own metadata and the committed data samples by
`python -m potentials.checkpoint_report --data sample --out docs/checkpoints.md`.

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

**Refits** (issue 21; `benchmarks/refits.sh`: the paper's causal budget on the v1
datasets, CQL at 10 epochs) replace a checkpoint here only by the rule of
`python -m potentials.replacement` (an upper bound at least the return-to-go on 95% of
the refit's states, and a higher Spearman away from falls; CQL by the Spearman clause
alone, a departure from issue 21's words, whose 95% clause names no method: its table
shows the word-for-word outcome beside it), and are installed by
`python -m potentials.install_refits DIR`, which keeps out any potential that an
unfinished benchmark run trained on. Their curves, early stops and
CPU-hours: `benchmarks/fit_curves.py DIR`.

Model cards (markdown with YAML front matter: env, method, datasets, hyperparameters,
hashes, license, the fit's library versions and cost, informativeness) are written by
`python -m potentials.checkpoint_report --data sample --cards DIR`, one per checkpoint.
Checkpoints made before library versions and costs were recorded (all packaged ones,
until they are refitted) say "not recorded".

"""


def report(
    registry: Registry,
    data: str = "auto",
    max_states: int = MAX_STATES,
    measured: list[Measured] | None = None,
) -> str:
    """The whole document: the informativeness section on ``data``, then the metadata."""
    head = [
        "| env | method | transitions | epochs | final losses | per dataset: mean potential "
        "vs mean return-to-go (share of states with potential >= return-to-go) | "
        "share overall | size | sha256 |",
        "|---|---|---:|---|---|---|---:|---:|---|",
    ]
    body = (
        informativeness_section(registry, data, max_states, measured)
        + ["", "## Causal bounds", ""]
        + causal_summary(registry)
        + ["", "## All checkpoints", ""]
        + head
        + rows(registry)
        + ["", "Commands:", "", COMMANDS_NOTE, ""]
        + commands(registry)
    )
    return PREAMBLE + "\n".join(body) + "\n"


def build_parser() -> OneLineErrorParser:
    """The CLI's parser."""
    p = OneLineErrorParser(
        prog=PROG, description=__doc__.splitlines()[0], formatter_class=DefaultsHelpFormatter
    )
    p.add_argument("--registry", type=Path, default=None, help="default: the package's")
    p.add_argument(
        "--data",
        choices=DATA_MODES,
        default="auto",
        help="the data the informativeness columns are computed on: the Minari datasets, "
        "the committed samples, none, or auto (Minari when local, else the sample)",
    )
    p.add_argument(
        "--max-states",
        type=argtype("positive_int"),
        default=MAX_STATES,
        help="states drawn from Minari data",
    )
    p.add_argument("--out", type=Path, default=None, help="write the markdown here")
    p.add_argument(
        "--cards",
        type=Path,
        default=None,
        metavar="DIR",
        help="also write a model card per checkpoint: DIR/<env_id>/<method>.md",
    )
    return p


def _main(argv: Sequence[str] | None) -> int:
    import torch

    torch.set_num_threads(1)  # the potentials are numpy; torch only loads Minari data
    args = build_parser().parse_args(argv)
    reg = load_registry(args.registry) if args.registry else package_registry()
    measured = measure_all(reg, args.data, args.max_states)
    text = report(reg, args.data, args.max_states, measured)
    print(text)
    if args.out:
        args.out.write_text(text)
    if args.cards:
        from potentials.model_cards import write_card

        for m in measured:
            entry = reg.checkpoints[(m.env_id, m.method)]
            write_card(args.cards, _metadata(entry), entry, m)
        print(f"wrote {len(measured)} model cards under {args.cards}")
    return 0


def write_doc() -> int:
    """Regenerate the checkout's ``docs/checkpoints.md`` (:data:`DOC_COMMAND`), as every
    tool that changes a packaged checkpoint must."""
    doc = PACKAGE_DIR.parent / "docs" / "checkpoints.md"
    return main(["--data", "sample", "--out", str(doc)])


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI: a user mistake is one ``error:`` line and exit 2."""
    return run_cli(lambda: _main(argv), PROG, resumable=False)


if __name__ == "__main__":
    sys.exit(main())
