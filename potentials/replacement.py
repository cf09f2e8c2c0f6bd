"""Whether a refit replaces the packaged checkpoint: issue 21's rule, on the same data.

    python -m potentials.replacement DIR [--registry FILE] [--data auto|minari|sample]
        [--max-states N] [--out FILE]

``DIR`` holds refits as ``potentials.fit --out DIR`` writes them
(``DIR/<env_id>/<method>.safetensors``, e.g. ``~/.cache/confounded-envs/refits/paper``).
For each one, the refit and the registered checkpoint of the same env ID and method are
judged on **the refit's data** (its datasets; the committed sample of their version, or
the Minari datasets), each potential against the return-to-go in its own units (its own
reward normalisation), so that the two are measured on the same states:

- the share of states where the potential is at least the return-to-go;
- Spearman(potential, return-to-go) over the states away from falls
  (:func:`potentials.informativeness.informativeness`).

The refit replaces the registered one only if it is at least the return-to-go on
:data:`SOUND_SHARE` of the states **and** its Spearman away from falls is higher
(:func:`decide`). This prints the table; it registers nothing
(``scripts/pretrain_potentials.py --register`` does, for the winners).

Example:
    >>> decide(Judged(0.99, 0.10, 100, "x"), Judged(0.97, 0.25, 100, "x"))[0]
    True
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from confounded_envs.argparsing import OneLineErrorParser, positive_int
from confounded_envs.checkpoints import Checkpoint, load_checkpoint
from confounded_envs.errors import UserError, run_cli
from confounded_envs.potential import MLPPotential
from confounded_envs.registry import Registry, load_registry, package_registry
from potentials.evaluation_data import MAX_STATES, eval_data, potential_values
from potentials.informativeness import informativeness

__all__ = ["SOUND_SHARE", "Judged", "Choice", "judge", "decide", "choose", "table", "main"]

PROG = "python -m potentials.replacement"
SOUND_SHARE = 0.95
"""a refit must be at least the return-to-go on this share of its data's states"""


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
    registered: Judged | None
    candidate: Judged
    replace: bool
    why: str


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


def decide(registered: Judged | None, candidate: Judged) -> tuple[bool, str]:
    """(replace?, why) under the rule above; an undefined Spearman loses to any other."""
    pct = 100 * candidate.sound_share
    if candidate.sound_share < SOUND_SHARE:
        return False, f"the refit is at least the return-to-go on {pct:.1f}% of states, under 95%"
    if registered is None:
        return True, f"sound on {pct:.1f}% of states; nothing registered to beat"

    def rho(j: Judged) -> float:
        return -math.inf if math.isnan(j.spearman_away) else j.spearman_away

    new, old = candidate.spearman_away, registered.spearman_away
    if rho(candidate) > rho(registered):
        return True, f"sound on {pct:.1f}% and Spearman away from falls {new:.3f} > {old:.3f}"
    return False, f"Spearman away from falls {new:.3f} is not above the registered {old:.3f}"


def choose(refits: str | Path, registry: Registry, mode: str, max_states: int) -> list[Choice]:
    """A :class:`Choice` per refit under ``refits``."""
    paths = sorted(Path(refits).glob("*/*.safetensors"))
    if not paths:
        raise UserError(
            f"no refits under {refits}: expected <env_id>/<method>.safetensors, "
            "as python -m potentials.fit --out DIR writes them."
        )
    out = []
    for path in paths:
        env_id, method = path.parent.name, path.stem
        cand = load_checkpoint(path)
        datasets = cand.metadata.datasets
        mine = judge(cand, datasets, mode, max_states)
        if mine is None:
            raise UserError(
                f"{path}: no data of its datasets {datasets} under --data {mode}; make the "
                "committed sample (bash benchmarks/remake_datasets.sh samples) or use "
                "--data minari with the datasets local."
            )
        entry = registry.checkpoints.get((env_id, method))
        theirs = None
        if entry is not None:
            old = load_checkpoint(
                entry.path, sha256=entry.sha256, metadata_sha256=entry.metadata_sha256
            )
            theirs = judge(old, datasets, mode, max_states)
        replace, why = decide(theirs, mine)
        out.append(Choice(env_id, method, path, theirs, mine, replace, why))
    return out


def _cells(j: Judged | None) -> list[str]:
    if j is None:
        return ["none", "n/a"]
    return [f"{100 * j.sound_share:.1f}%", f"{j.spearman_away:.3f}"]


def table(choices: list[Choice]) -> str:
    """The markdown table of the choices, with the data they were judged on."""
    lines = [
        "| env ID | method | refit: >= RTG | refit: Spearman away | registered: >= RTG | "
        "registered: Spearman away | states | replace? | why |",
        "|---|---|---:|---:|---:|---:|---:|---|---|",
    ]
    for c in choices:
        cells = [c.env_id, c.method, *_cells(c.candidate), *_cells(c.registered)]
        cells += [f"{c.candidate.n_states:,}", "**yes**" if c.replace else "no", c.why]
        lines.append("| " + " | ".join(cells) + " |")
    data = sorted({c.candidate.data for c in choices})
    lines += ["", "Judged on the refits' data: " + "; ".join(data) + "."]
    return "\n".join(lines)


def build_parser() -> OneLineErrorParser:
    p = OneLineErrorParser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("refits", type=Path, help="refit checkpoints: DIR/<env_id>/<method>")
    p.add_argument("--registry", type=Path, help="default: the package's")
    p.add_argument("--data", choices=["auto", "minari", "sample"], default="auto")
    p.add_argument("--max-states", type=positive_int, default=MAX_STATES)
    p.add_argument("--out", type=Path, help="also write the table here")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    def run() -> int:
        registry = load_registry(args.registry) if args.registry else package_registry()
        text = table(choose(args.refits, registry, args.data, args.max_states))
        print(text)
        if args.out:
            args.out.write_text(text + "\n")
        return 0

    return run_cli(run, PROG)


if __name__ == "__main__":
    sys.exit(main())
