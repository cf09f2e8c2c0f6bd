"""docs/results.md's tables are what ``summarize`` makes of the committed eval logs.

The headline runs' ``eval.csv`` files are committed under ``docs/results/pilot/runs`` (the
models and replay buffers are not), so anyone can rerun ``summarize`` on them; this
test does, and checks that the committed tables are its output.
"""

from __future__ import annotations

import re
from pathlib import Path

from confounded_envs.benchmark.summarize import SummaryOptions, load_ref_scores, summarize

RESULTS = Path(__file__).parents[2] / "docs" / "results" / "pilot"


def _scores_part(markdown: str) -> str:
    """The per-env tables (before the bootstrap sections, which this test skips for speed)."""
    return markdown.split("## Best return normalised")[0]


def test_results_tables_are_summarize_of_the_committed_eval_logs(tmp_path):
    committed = (RESULTS / "summary.md").read_text()
    max_steps = int(re.search(r"up to step ([\d,]+)", committed).group(1).replace(",", ""))
    opts = SummaryOptions(
        ci=False,
        max_steps=max_steps,
        ref_scores=load_ref_scores(RESULTS.parent / "ref_scores.json"),
        ref_source="--ref-scores docs/results/ref_scores.json",  # as the CLI names it
    )
    fresh = summarize(RESULTS / "runs", tmp_path, opts, plots=False)
    assert _scores_part(fresh.markdown) == _scores_part(committed), (
        "docs/results/pilot/summary.md is stale: rerun the summarize command in docs/results.md"
    )
    best_row = next(line for line in committed.splitlines() if line.startswith("| Confounded"))
    assert best_row in (RESULTS.parents[1] / "results.md").read_text()
