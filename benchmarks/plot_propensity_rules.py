"""Plot the exact comparison of the rules for p from its committed table.

    python benchmarks/plot_propensity_rules.py [docs/results/propensity_rules_tabular.md]

Reads the markdown that ``benchmarks/propensity_rules_tabular.py`` writes (one table per
form of the bound) and draws, per form, each (behaviour, sigma, rule) row's tightness
against its Spearman correlation with the behaviour's value: informative bounds sit top
left. A hollow marker is a row where the bound fell below V* in some state. Writes the
PNG beside the table.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

DEFAULT = Path("docs/results/propensity_rules_tabular.md")
MARKERS = {"+1": "^", "+0": "o", "-1": "v"}


def read_tables(text: str) -> dict[str, list[dict[str, str]]]:
    """form -> its rows, each a dict of the table's columns (as text)."""
    tables: dict[str, list[dict[str, str]]] = {}
    form, header = None, None
    for line in text.splitlines():
        if m := re.match(r"## Form `(\w+)`", line):
            form, header = m.group(1), None
        elif form and line.startswith("| ") and header is None:
            header = [c.strip() for c in line.strip("|").split("|")]
        elif form and header and line.startswith("| "):
            cells = [c.strip() for c in line.strip("|").split("|")]
            tables.setdefault(form, []).append(dict(zip(header, cells, strict=True)))
    return tables


def plot(tables: dict[str, list[dict[str, str]]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rules = list(dict.fromkeys(r["rule"] for rows in tables.values() for r in rows))
    colours = dict(zip(rules, plt.rcParams["axes.prop_cycle"].by_key()["color"], strict=False))
    fig, axes = plt.subplots(1, len(tables), figsize=(5 * len(tables), 4.5), sharey=True)
    for ax, (form, rows) in zip(axes, tables.items(), strict=True):
        for r in rows:
            sound = r["CMDPs sound"] == "100%"
            c = colours[r["rule"]]
            ax.scatter(
                float(r["tightness"]),
                float(r["Spearman V^beta"]),
                marker=MARKERS[r["expertise"]],
                facecolors=c if sound else "none",
                edgecolors=c,
                s=40,
            )
        ax.set_title(f"form: {form}")
        ax.set_xlim(-0.05, 1.05)  # the same scale in every panel
        ax.set_xlabel("tightness (0: V*, 1: the ceiling)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("Spearman with the behaviour's value")
    for rule, c in colours.items():
        axes[-1].scatter([], [], color=c, label=rule)
    for e, m in MARKERS.items():
        axes[-1].scatter([], [], marker=m, color="grey", label=f"expertise {e}")
    axes[-1].legend(fontsize=7, loc="lower left")
    fig.suptitle("The data weight p, rule by rule (exact; hollow: unsound somewhere)")
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("table", type=Path, nargs="?", default=DEFAULT)
    args = parser.parse_args(argv)
    tables = read_tables(args.table.read_text())
    if not tables:
        parser.error(
            f"{args.table} holds no '## Form' tables; make it with propensity_rules_tabular.py"
        )
    out = args.table.with_suffix(".png")
    plot(tables, out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
