"""The causal bound under each rule for its data weight p, solved exactly on finite CMDPs.

    python benchmarks/propensity_rules_tabular.py [--cmdps 20] [--out FILE.md]

The tabular analogue of the causal fit's ``--propensity`` choice (issue 21, item 2):
finite CMDPs whose 21 actions are a grid on [-1, 1], rewards and transitions smooth in
the action, a behaviour policy that sees the confounder and plays a discretised
Gaussian of spread ``sigma`` around an action that depends on it
(:func:`potentials.exact_weights.ordered_cmdp`). For every rule
(:func:`potentials.exact_weights.data_weight`) the causal bound is solved exactly, in
the fit's outer form (``behaviour``, Algorithm 1), in the fit's own target (``fit``: that
form with the fit's road not taken) and in Theorem 1's (``max``), and
compared with V* (soundness, tightness) and with the behaviour's own value V^beta (the
Spearman correlation over states: what the data's return-to-go would show).

Three behaviour policies: ``expertise`` 1 (plays near the best action for its
confounder: its data flatter the actions it takes), 0 (a random habit per confounder),
-1 (plays near the worst: the data make the taken actions look bad, the hard case for
soundness). Infinite data: no fitting error, so what differs is the rule alone.
"""

from __future__ import annotations

import argparse
import sys
from datetime import date
from pathlib import Path

import numpy as np

from potentials.exact_weights import compare_rules, ordered_cmdp

GAMMA = 0.9
SIGMAS = (0.1, 0.2, 0.4)
EXPERTISE = (1.0, 0.0, -1.0)
RULES: dict[str, dict] = {
    "Theorem 1 (cell probability)": {"rule": "theorem"},
    # each alternative's log density clamped, as the packaged fits (and this table's
    # committed run, 2026-12-18, made before the fit's alternatives_clamp option)
    "paper (gap 0.1)": {"rule": "paper", "gap": 0.1, "alternatives_clamp": "each"},
    "box 0.1": {"rule": "box", "gap": 0.1},
    "box 0.3": {"rule": "box", "gap": 0.3},
    "box 0.5": {"rule": "box", "gap": 0.5},
    "constant 0.55": {"rule": "constant", "level": 0.55},
}
COLUMNS = (
    ("p median", "weight_median", "{:.2f}"),
    ("sound states", "sound_share", "{:.1%}"),
    ("CMDPs sound", "all_sound", "{:.0%}"),
    ("tightness", "tightness", "{:.2f}"),
    ("Spearman V^beta", "spearman_behaviour", "{:+.2f}"),
    ("Spearman V*", "spearman_optimal", "{:+.2f}"),
)


def run(n_cmdps: int) -> dict:
    """(form, expertise, sigma, rule) -> the mean of each column over ``n_cmdps`` CMDPs."""
    out: dict = {}
    for e in EXPERTISE:
        for sigma in SIGMAS:
            per: dict = {}
            for seed in range(n_cmdps):
                cmdp, grid = ordered_cmdp(seed=seed, spread=sigma, expertise=e)
                for form, by_rule in compare_rules(cmdp, grid, GAMMA, RULES).items():
                    for name, r in by_rule.items():
                        row = {**vars(r), "all_sound": float(r.sound_share == 1.0)}
                        per.setdefault((form, name), []).append(row)
            for (form, name), rows in per.items():
                out[form, e, sigma, name] = {k: np.mean([r[k] for r in rows]) for k in rows[0]}
    return out


def table(res: dict, form: str) -> list[str]:
    head = "| expertise | sigma | rule | " + " | ".join(c for c, _, _ in COLUMNS) + " |"
    lines = [head, "|" + "---|" * 3 + "---:|" * len(COLUMNS)]
    for e in EXPERTISE:
        for sigma in SIGMAS:
            for name in RULES:
                r = res[form, e, sigma, name]
                cells = " | ".join(fmt.format(r[k]) for _, k, fmt in COLUMNS)
                lines.append(f"| {e:+.0f} | {sigma} | {name} | {cells} |")
    return lines


def report(n_cmdps: int) -> str:
    res = run(n_cmdps)
    lines = [
        "# The data weight p, rule by rule, on finite CMDPs (exact)",
        "",
        f"`python benchmarks/propensity_rules_tabular.py --cmdps {n_cmdps}`, {date.today()}; "
        f"{n_cmdps} random CMDPs a row (30 states, 21 actions on [-1, 1], 3 confounders, "
        f"gamma {GAMMA}, infinite data). Means over the CMDPs; 'sound states' is the share "
        "of states where the bound is at least V*, 'CMDPs sound' the share of CMDPs where "
        "it is in every state, tightness (bound - V*) / (ceiling - V*).",
        "",
    ]
    for form, what in (
        ("behaviour", "Algorithm 1's outer form (the bound averages over the data's actions), "
         "Theorem 1's road not taken (b + gamma max_s' V)"),
        ("fit", "the fit's own target: Algorithm 1's outer form, and the fit's road not taken "
         "(the best V among the logged next state and the 25 pushed alternatives' next "
         "states from the confounded model T~, 20 draws a state-action)"),
        ("max", "Theorem 1 (the bound maximises over actions; sound for P(x|s))"),
    ):  # fmt: skip
        lines += [f"## Form `{form}`: {what}", "", *table(res, form), ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cmdps", type=int, default=20, help="random CMDPs a row")
    parser.add_argument("--out", type=Path, default=None, help="also write the report here")
    args = parser.parse_args(argv)
    text = report(args.cmdps)
    print(text)
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
