"""Whether a refit replaces the incumbent checkpoint: issue 21's rule, on the same data.

    python -m potentials.replacement DIR [--registry FILE | --against DIR2]
        [--data auto|minari|sample] [--max-states N] [--out FILE]

``DIR`` holds refits as ``potentials.fit --out DIR`` writes them
(``DIR/<env_id>/<method>.safetensors``, e.g. ``~/.cache/confounded-envs/refits/paper``).
For each one, the refit and the incumbent (the registered checkpoint of the same env ID
and method; with ``--against DIR2``, the one in ``DIR2``, as in issue 21 item 2's side
by side of the ``box`` and ``paper`` refits) are judged on **the refit's data** (its
datasets: the committed sample of their version, or the Minari datasets), each potential
against the return-to-go in its own units (its own reward normalisation), so that the
two are measured on the same states:

- the share of states where the potential is at least the return-to-go;
- Spearman(potential, return-to-go) over the states away from falls
  (:func:`potentials.informativeness.informativeness`).

The refit replaces the incumbent only if it is at least the return-to-go on
:data:`SOUND_SHARE` of the states **and** its Spearman away from falls is higher
(:func:`decide`). The first clause is for the potentials that claim to be upper bounds
(:data:`UPPER_BOUNDS`: the causal fit). CQL's value is conservative by design, a lower
bound where it works, so "at least the return-to-go" is not a property it claims (the
packaged CQL checkpoints are at least the return-to-go on 15-67% of their states): a CQL
refit is judged by the Spearman clause alone. Decided on 2026-12-18, before any refit
ran. This prints the table; it registers nothing
(``python -m potentials.install_refits DIR`` installs the winners).

Example:
    >>> decide(Judged(0.99, 0.10, 100, "x"), Judged(0.97, 0.25, 100, "x"))[0]
    True
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from confounded_envs.argparsing import OneLineErrorParser, positive_int
from confounded_envs.checkpoints import Checkpoint, load_checkpoint
from confounded_envs.errors import UserError, run_cli
from confounded_envs.potential import MLPPotential
from confounded_envs.registry import CheckpointEntry, load_registry, package_registry
from potentials.checkpoint_report import NOT_VALUES
from potentials.evaluation_data import MAX_STATES, eval_data, potential_values
from potentials.informativeness import informativeness

__all__ = [
    "SOUND_SHARE",
    "UPPER_BOUNDS",
    "Judged",
    "Choice",
    "judge",
    "decide",
    "refits_in",
    "choose",
    "table",
    "add_judging_args",
    "emit",
    "main",
]

PROG = "python -m potentials.replacement"
SOUND_SHARE = 0.95
"""an upper bound's refit must be at least the return-to-go on this share of its data's states"""
UPPER_BOUNDS = frozenset({"causal"})
"""the methods whose potential claims to bound the return-to-go from above"""


@dataclass(frozen=True)
class Judged:
    """One potential on one set of states."""

    sound_share: float
    """share of states where the potential is at least the return-to-go"""
    spearman_away: float
    """Spearman(potential, return-to-go) away from falls (NaN: undefined)"""
    n_states: int
    data: str
    """what the states are (the sample's path, or the Minari datasets)"""


@dataclass(frozen=True)
class Choice:
    env_id: str
    method: str
    refit: Path
    incumbent: Judged | None
    candidate: Judged
    replace: bool
    why: str
    literal: bool | None = None
    """the issue's rule read word for word, the 95% clause for every value (the CQL
    exemption's counterfactual, shown beside it); None where not judged (T-REX)"""


def judge(ckpt: Checkpoint, datasets: Sequence[str], mode: str, max_states: int) -> Judged | None:
    """``ckpt`` on the states of ``datasets`` (None: no such data under ``mode``)."""
    meta = dataclasses.replace(ckpt.metadata, datasets=list(datasets))  # its own units
    found = eval_data(meta, mode, max_states)
    if found is None:
        return None
    phi = potential_values(MLPPotential(ckpt), found.obs)
    stats = informativeness(phi, found.rtg, None, found.steps_to_termination)
    share = float(np.mean(phi >= found.rtg))
    return Judged(share, stats.spearman_away, stats.n_states, found.label)


def decide(incumbent: Judged | None, candidate: Judged, method: str = "causal") -> tuple[bool, str]:
    """(replace?, why) under the rule above; an undefined Spearman loses to any other.

    A potential that is not a value (T-REX's learned reward) is not judged: the rule
    compares a value with the return-to-go.
    """
    if method in NOT_VALUES:
        return False, f"not judged: the rule needs a value, and {method}'s is {NOT_VALUES[method]}"
    pct = 100 * candidate.sound_share
    bound = method in UPPER_BOUNDS
    if bound and candidate.sound_share < SOUND_SHARE:
        return False, f"the refit is at least the return-to-go on {pct:.1f}% of states, under 95%"
    sound = f"sound on {pct:.1f}%" if bound else f"not an upper bound ({pct:.1f}% >= RTG)"
    if incumbent is None:
        return True, f"{sound}; no incumbent to beat"

    def rho(j: Judged) -> float:
        return -math.inf if math.isnan(j.spearman_away) else j.spearman_away

    new, old = candidate.spearman_away, incumbent.spearman_away
    if rho(candidate) > rho(incumbent):
        return True, f"{sound} and Spearman away from falls {new:.3f} > {old:.3f}"
    return False, f"Spearman away from falls {new:.3f} is not above the incumbent's {old:.3f}"


def refits_in(directory: str | Path) -> dict[tuple[str, str], CheckpointEntry]:
    """The checkpoints of ``directory/<env_id>/<method>.safetensors``, by (env ID, method)."""
    paths = sorted(Path(directory).glob("*/*.safetensors"))
    if not paths:
        raise UserError(
            f"no refits under {directory}: expected <env_id>/<method>.safetensors, "
            "as python -m potentials.fit --out DIR writes them."
        )
    return {(p.parent.name, p.stem): CheckpointEntry(p.parent.name, p.stem, p) for p in paths}


def choose(
    refits: str | Path,
    incumbents: Mapping[tuple[str, str], CheckpointEntry],
    mode: str,
    max_states: int,
) -> list[Choice]:
    """A :class:`Choice` per refit under ``refits`` against ``incumbents`` (a registry's
    ``checkpoints``, or :func:`refits_in` of another directory)."""
    out = []
    for (env_id, method), found in refits_in(refits).items():
        path = found.path
        cand = load_checkpoint(path)
        datasets = cand.metadata.datasets
        mine = judge(cand, datasets, mode, max_states)
        if mine is None:
            raise UserError(
                f"{path}: no data of its datasets {datasets} under --data {mode}; make the "
                "committed sample (bash benchmarks/remake_datasets.sh samples) or use "
                "--data minari with the datasets local."
            )
        entry = incumbents.get((env_id, method))
        theirs = None
        if entry is not None:
            old = load_checkpoint(
                entry.path, sha256=entry.sha256, metadata_sha256=entry.metadata_sha256
            )
            theirs = judge(old, datasets, mode, max_states)
            if theirs is None:  # the same data as the refit's: not expected; never a win
                raise UserError(f"{entry.path}: could not be judged on {mine.data}.")
        replace, why = decide(theirs, mine, method)
        literal = None if method in NOT_VALUES else decide(theirs, mine, "causal")[0]
        out.append(Choice(env_id, method, path, theirs, mine, replace, why, literal))
    return out


def _cells(j: Judged | None) -> list[str]:
    if j is None:
        return ["none", "n/a"]
    return [f"{100 * j.sound_share:.1f}%", f"{j.spearman_away:.3f}"]


def table(choices: list[Choice]) -> str:
    """The markdown table of the choices, with the data they were judged on."""
    lines = [
        "| env ID | method | refit: >= RTG | refit: Spearman away | incumbent: >= RTG | "
        "incumbent: Spearman away | states | replace? | why | word for word |",
        "|---|---|---:|---:|---:|---:|---:|---|---|---|",
    ]
    for c in choices:
        cells = [c.env_id, c.method, *_cells(c.candidate), *_cells(c.incumbent)]
        cells += [f"{c.candidate.n_states:,}", "**yes**" if c.replace else "no", c.why]
        cells.append("n/a" if c.literal is None else ("yes" if c.literal else "no"))
        lines.append("| " + " | ".join(cells) + " |")
    data = sorted({c.candidate.data for c in choices})
    lines += [
        "",
        "Judged on the refits' data: " + "; ".join(data) + ".",
        "",
        f'"word for word": issue 21\'s rule with its {SOUND_SHARE:.0%} clause applied to every '
        'value, CQL\'s lower bound included; "replace?" exempts CQL from that clause '
        "(the module's docstring says why).",
    ]
    return "\n".join(lines)


def add_judging_args(p: OneLineErrorParser) -> None:
    """The flags of every tool that judges refits: the refits, their data, ``--out``."""
    p.add_argument("refits", type=Path, help="refit checkpoints: DIR/<env_id>/<method>")
    p.add_argument("--data", choices=["auto", "minari", "sample"], default="auto")
    p.add_argument("--max-states", type=positive_int, default=MAX_STATES)
    p.add_argument("--out", type=Path, help="also write the table here")


def emit(text: str, out: Path | None) -> int:
    """Print ``text``, and write it to ``out`` when given; exit status 0."""
    print(text)
    if out:
        out.write_text(text + "\n")
    return 0


def build_parser() -> OneLineErrorParser:
    p = OneLineErrorParser(prog=PROG, description=__doc__.splitlines()[0])
    add_judging_args(p)
    against = p.add_mutually_exclusive_group()
    against.add_argument(
        "--registry", type=Path, help="the incumbents' registry (default: the package's)"
    )
    against.add_argument(
        "--against", type=Path, metavar="DIR2", help="the incumbents: the refits in DIR2"
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    def run() -> int:
        if args.against:
            incumbents = refits_in(args.against)
        else:
            reg = load_registry(args.registry) if args.registry else package_registry()
            incumbents = reg.checkpoints
        return emit(table(choose(args.refits, incumbents, args.data, args.max_states)), args.out)

    return run_cli(run, PROG)


if __name__ == "__main__":
    sys.exit(main())
