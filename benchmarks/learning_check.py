"""The batched engine's learning check (issue 19, item 4): its committed plan, applied.

    python benchmarks/learning_check.py [--plan docs/results/plan_learning_check.yaml]
        [--root ~/.cache/confounded-envs/learning_check] [--out docs/results/learning_check.md]

Reads the plan and each variant's run tree (``<root>/<variant>/<task>/<method>/seed<k>/
eval.csv``; without ``--root``, the ``out`` the plan gives each variant), scores every
run with summarize's own per-seed functions (AUC: the mean eval return up to the budget;
final: the mean of the last ceil(10%) of those evaluations), and applies the plan's rule
to each gated variant against the reference, on both metrics:

    mean(gated) >= ratio_min * mean(reference), and the one-sided exact permutation p
    for "gated below reference" (statistic: the difference of means) > p_min.

Stage 1 uses the plan's ``seeds``; a stage-1 failure calls for the seeds that
``rule.on_fail_stage1`` adds ("add seeds 5-9 ..."), and the same rule once on all of
them. No verdict is given until every gated run (reference included) of the stage
reaches the budget: the report says which runs are missing and how far they are.
Writes the markdown report and ``learning_check.png`` (the mean eval curves with a
+- std band) beside it. Exits 2 on a bad plan or tree (one ``error:`` line).
"""

from __future__ import annotations

import argparse
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml

from confounded_envs.benchmark.compare import bootstrap_diff_ci, permutation_test
from confounded_envs.benchmark.markdown import md_table
from confounded_envs.benchmark.prereg import run_gaps, seed_list
from confounded_envs.benchmark.protocol import EVAL_KEYS, protocol_of
from confounded_envs.benchmark.results import CONFIG_FILE, run_dir
from confounded_envs.benchmark.stats import FINAL_SHARE, seed_stats
from confounded_envs.benchmark.summarize import load_evals
from confounded_envs.errors import UserError, run_cli

PLAN = Path(__file__).parents[1] / "docs" / "results" / "plan_learning_check.yaml"
METRICS = {"auc": "auc", "final": "final_window"}  # the plan's names -> seed_stats columns
PROG = "python benchmarks/learning_check.py"


@dataclass
class CheckPlan:
    """The parts of the learning-check plan the rule needs."""

    path: Path
    task: str
    method: str
    stage1: tuple[int, ...]
    stage2: tuple[int, ...]
    budget: int
    every: int
    reference: str
    gated: tuple[str, ...]
    variants: dict[str, Path]
    ratio_min: float
    p_min: float
    eval_episodes: int = 10
    settings: dict[str, dict[str, Any]] = field(default_factory=dict)  # variant -> its entry


@dataclass
class Outcome:
    """One variant against the reference at one stage's seeds."""

    variant: str
    stage: int
    seeds: tuple[int, ...]
    per_seed: pd.DataFrame  # seed, arm (variant or reference), auc, final_window
    rows: list[dict[str, Any]] = field(default_factory=list)  # per metric

    @property
    def passed(self) -> bool:
        return all(r["pass"] for r in self.rows)


# -- the plan ------------------------------------------------------------------------------
def _added_seeds(text: str, path: Path) -> tuple[int, ...]:
    """The seeds ``on_fail_stage1`` adds: its ``seeds A-B`` (the plan states stage 2 in
    words; reading them here keeps the committed plan the one owner of the rule)."""
    m = re.search(r"seeds (\d+)\s*-\s*(\d+)", text or "")
    if not m:
        raise UserError(f"{path}: rule.on_fail_stage1 names no 'seeds A-B' to add: {text!r}")
    return tuple(range(int(m.group(1)), int(m.group(2)) + 1))


def load_check_plan(path: Path, root: Path | None) -> CheckPlan:
    """The plan file's rule, seeds and trees (``root/<variant>`` with ``--root``).

    Raises:
        UserError: a YAML error or a missing key, naming the file.
    """
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise UserError(f"{path}: cannot read the plan ({e})") from None
    try:
        rule, variants = data["rule"], data["variants"]
        trees = {
            name: (root / name if root else Path(v["out"]).expanduser())
            for name, v in variants.items()
        }
        stage1 = tuple(int(s) for s in data["seeds"])
        return CheckPlan(
            path, str(data["task"]), str(data["method"]), stage1,
            tuple(sorted(set(stage1) | set(_added_seeds(rule["on_fail_stage1"], path)))),
            int(data["budget_steps"]), int(data["eval_every"]), str(data["reference"]),
            tuple(data["gated"]), trees, float(rule["ratio_min"]), float(rule["p_min"]),
            int(data["eval_episodes"]), {name: dict(v) for name, v in variants.items()},
        )  # fmt: skip
    except (KeyError, TypeError, ValueError) as e:
        raise UserError(f"{path}: not a learning-check plan (missing or bad {e})") from None


# -- the runs ------------------------------------------------------------------------------
def load_runs(plan: CheckPlan) -> pd.DataFrame:
    """Every variant's evaluations of the plan's task and method, with a ``variant`` column
    (a tree that does not exist yet has no runs)."""
    frames = []
    for name, tree in plan.variants.items():
        if not tree.is_dir():
            continue
        try:
            ev = load_evals(tree)
        except UserError as e:
            if "no <env>/<method>/seed<k>" in str(e):
                continue  # a tree with no evaluations yet
            raise
        ev = ev[(ev["env"] == plan.task) & (ev["method"] == plan.method)]
        frames.append(ev.assign(variant=name))
    cols = ["env", "method", "seed", "timesteps", "mean_return", "variant"]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=cols)


def gaps(plan: CheckPlan, runs: pd.DataFrame, variants: list[str], seeds: tuple[int, ...]):
    """What the variants' runs at ``seeds`` lack (no run, short of the budget, off-cadence)."""
    out = []
    for v in variants:
        out += run_gaps(v, runs[runs["variant"] == v], seeds, plan.budget, plan.every)
    return out


def _config(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text()) if path.is_file() else None
    except json.JSONDecodeError as e:
        raise UserError(f"{path} is damaged ({e.msg}): rerun its run's command") from None


def _planned(plan: CheckPlan, name: str) -> dict[str, Any]:
    """What the plan fixes of a variant's runs, as ``config.json`` spells it."""
    v = plan.settings.get(name, {})
    out: dict[str, Any] = {"eval_every": plan.every, "eval_episodes": plan.eval_episodes}
    if "engine" in v:
        out["engine"] = v["engine"]
    if v.get("engine") == "batched" and "precision" in v:
        out["precision_applied"] = v["precision"]
    return out


def protocol_problems(plan: CheckPlan) -> list[str]:
    """One line per setting on which the plan's runs (those with a ``config.json``) part
    from the plan, or from each other: the evaluation across every variant, the learner
    within a variant, and the SAC settings across variants but for the policy frequency
    the plan gives each (the engines and snapshot cadences differ by design)."""
    seen: dict[tuple[str, str], dict[str, Path]] = {}
    problems = []
    for name, tree in plan.variants.items():
        for seed in plan.stage2:
            run = run_dir(tree, plan.task, plan.method, seed)
            config = _config(run / CONFIG_FILE)
            if config is None:
                continue
            proto = protocol_of(config)
            sac = dict(proto.get("sac") or {})
            pf = sac.pop("policy_frequency", None)
            want = plan.settings.get(name, {}).get("policy_frequency")
            if want is not None and pf != want:
                problems.append(f"{run}: policy_frequency {pf}, {want} in the plan's {name}")
            for key, value in _planned(plan, name).items():
                if proto.get(key) != value:
                    problems.append(f"{run}: {key} {proto.get(key)}, {value} in the plan")
            groups = {(k, ""): proto[k] for k in EVAL_KEYS}
            groups |= {(k, name): v for k, v in proto.items() if k not in EVAL_KEYS}
            groups[("sac but policy_frequency", "")] = sac
            for group, value in groups.items():
                seen.setdefault(group, {}).setdefault(json.dumps(value, sort_keys=True), run)
    for (key, variant), values in seen.items():
        if len(values) > 1:
            among = f" of {variant}" if variant else ""
            cases = "; ".join(f"{v} in {run}" for v, run in values.items())
            problems.append(f"{key} differs between the runs{among}: {cases}")
    return problems


def per_seed_scores(plan: CheckPlan, runs: pd.DataFrame) -> pd.DataFrame:
    """AUC and final-window mean per (variant, seed), by summarize's ``seed_stats``."""
    cut = runs[runs["timesteps"] <= plan.budget]
    frames = [
        seed_stats(g.drop(columns="variant")).assign(variant=v) for v, g in cut.groupby("variant")
    ]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


# -- the rule ------------------------------------------------------------------------------
def compare(plan: CheckPlan, scores: pd.DataFrame, variant: str, stage: int) -> Outcome:
    """The rule's numbers for ``variant`` against the reference at stage ``stage`` (1 or 2)."""
    seeds = plan.stage1 if stage == 1 else plan.stage2
    mine = scores[scores["seed"].isin(seeds)]
    out = Outcome(variant, stage, seeds, mine[mine["variant"].isin([variant, plan.reference])])
    for name, col in METRICS.items():
        a = mine.loc[mine["variant"] == variant].sort_values("seed")[col].to_numpy()
        b = mine.loc[mine["variant"] == plan.reference].sort_values("seed")[col].to_numpy()
        perm = permutation_test(a, b)
        lo, hi = bootstrap_diff_ci(a, b)
        ratio_ok = a.mean() >= plan.ratio_min * b.mean()  # not the ratio: safe for b <= 0
        row = {"metric": name, "mean": a.mean(), "ref_mean": b.mean(), "ratio": a.mean() / b.mean()}
        row.update({"p": perm.p_less, "exact": perm.exact, "splits": perm.n_splits})
        row.update({"diff": a.mean() - b.mean(), "lo": lo, "hi": hi})
        row["pass"] = bool(ratio_ok and perm.p_less > plan.p_min)
        out.rows.append(row)
    return out


def verdict(plan: CheckPlan, runs: pd.DataFrame, scores: pd.DataFrame, variant: str):
    """(verdict line, the outcomes to show, the runs missing) for a gated variant."""
    pair = [plan.reference, variant]
    missing = gaps(plan, runs, pair, plan.stage1)
    if missing:
        return "incomplete: no verdict until every gated run reaches the budget", [], missing
    first = compare(plan, scores, variant, 1)
    if first.passed:
        return "pass at stage 1: batched becomes the default engine", [first], []
    missing = gaps(plan, runs, pair, plan.stage2)
    if missing:
        seeds = seed_list(plan.stage2)
        return f"fail at stage 1 -> stage 2 needed (seeds {seeds})", [first], missing
    second = compare(plan, scores, variant, 2)
    if second.passed:
        return "pass at stage 2: batched becomes the default engine", [first, second], []
    return "fail at stage 2: sb3 stays the default engine", [first, second], []


# -- the report ----------------------------------------------------------------------------
def _pm(x: np.ndarray) -> str:
    return f"{x.mean():.0f} ± {x.std(ddof=1):.0f}" if len(x) > 1 else f"{x.mean():.0f}"


def _seed_table(plan: CheckPlan, out: Outcome) -> str:
    """Per-seed AUC and final of the variant and the reference, then mean ± std (ddof=1)."""
    arms = [plan.reference, out.variant]
    header = ["Seed"] + [f"{a} {m}" for m in METRICS for a in arms]
    table = out.per_seed.pivot_table(index="seed", columns="variant", values=list(METRICS.values()))
    rows = [
        [str(seed)] + [f"{table.at[seed, (col, a)]:.0f}" for col in METRICS.values() for a in arms]
        for seed in table.index
    ]
    rows.append(
        ["mean ± std"] + [_pm(table[(col, a)].dropna().to_numpy()) for col in METRICS.values()
                          for a in arms]
    )  # fmt: skip
    return md_table(header, rows)


def _rule_table(plan: CheckPlan, out: Outcome, gate: bool) -> str:
    v, ref = out.variant, plan.reference
    header = ["Metric", f"Ratio of means {v}/{ref}", f"p ({v} below {ref})",
              "Difference [95% CI]", "Rule"]  # fmt: skip
    rows = []
    for r in out.rows:
        how = f"exact, {r['splits']:,} splits" if r["exact"] else f"MC, {r['splits']:,} splits"
        rule = (
            ("pass" if r["pass"] else "fail")
            if gate
            else ("would pass" if r["pass"] else "would fail")
        )
        rows.append(
            [r["metric"], f"{r['ratio']:.3f}", f"{r['p']:.3f} ({how})",
             f"{r['diff']:.0f} [{r['lo']:.0f}, {r['hi']:.0f}]", rule]
        )  # fmt: skip
    return md_table(header, rows)


def _section(
    plan: CheckPlan, title: str, outs: list[Outcome], line: str, missing: list[str], gate: bool
) -> str:
    parts = [f"## {title}"]
    for out in outs:
        parts.append(f"Stage {out.stage}, seeds {seed_list(out.seeds)}:")
        parts += [_seed_table(plan, out), _rule_table(plan, out, gate)]
    parts.append(f"**{'Verdict' if gate else 'Reading'}: {line}.**")
    if gate and outs and outs[-1].passed:
        parts.append(_what_a_pass_says(plan, outs))
    if missing:
        parts.append("Runs missing or short:\n\n" + "\n".join(f"- {m}" for m in missing))
    return "\n\n".join(parts)


def _what_a_pass_says(plan: CheckPlan, outs: list[Outcome]) -> str:
    """A pass is no evidence of a deficit, not evidence of none: the largest deficit each
    metric's CI leaves open, and the second chance a failed first stage gives."""
    last = outs[-1]
    open_ = ", ".join(
        f"{-r['lo'] / r['ref_mean']:.0%} on {r['metric']}" for r in last.rows if r["lo"] < 0
    )
    text = (
        f"What the pass says: at this power the rule found no evidence that {last.variant} "
        f"learns worse than {plan.reference}. It does not show that they learn alike"
    )
    text += (
        f": the 95% CIs leave open a deficit of up to {open_} of the {plan.reference} mean."
        if open_
        else "."
    )
    if len(outs) > 1:
        text += (
            " The rule passes at either stage, so a variant that fails stage 1 has a second "
            "chance: the design leans towards passing."
        )
    return text


def _beside(plan: CheckPlan, runs: pd.DataFrame, scores: pd.DataFrame, variant: str):
    """An ungated variant at the latest stage its runs (and the reference's) complete."""
    pair = [plan.reference, variant]
    for stage, seeds in ((2, plan.stage2), (1, plan.stage1)):
        if not gaps(plan, runs, pair, seeds):
            out = compare(plan, scores, variant, stage)
            return (
                f"not a gate; at stage {stage} the rule would {'pass' if out.passed else 'fail'}",
                [out],
                [],
            )
    return "not a gate; its stage-1 runs are not all there", [], gaps(plan, runs, pair, plan.stage1)


def report(plan: CheckPlan, runs: pd.DataFrame) -> str:
    """The markdown of ``docs/results/learning_check.md``."""
    scores = per_seed_scores(plan, runs)
    n_evals = plan.budget // plan.every
    head = (
        f"# Learning check: does the batched engine learn as well as SB3?\n\n"
        f"Written by `{PROG}` from the plan `{plan.path.name}` (committed before its runs). "
        f"{plan.task}, method {plan.method}, budget {plan.budget:,} steps, evaluations every "
        f"{plan.every:,} ({n_evals}). Per seed: AUC, the mean eval return over the evaluations "
        f"up to the budget; final, the mean of the last ceil({FINAL_SHARE:.0%}) of them. "
        f"± is the sample std over seeds (ddof=1). Rule, on both metrics: mean >= "
        f"{plan.ratio_min:g} x the {plan.reference} mean, and the one-sided exact permutation p "
        f'for "below {plan.reference}" > {plan.p_min:g}; stage 1 seeds '
        f"{seed_list(plan.stage1)}, on failure once more with seeds {seed_list(plan.stage2)}. "
        f"The difference's 95% CI is a bootstrap over both arms' seeds, each resampled on its own."
    )
    parts = [head]
    for v in plan.gated:
        line, outs, missing = verdict(plan, runs, scores, v)
        parts.append(
            _section(plan, f"{v} against {plan.reference} (gated)", outs, line, missing, True)
        )
    for v in plan.variants:
        if v != plan.reference and v not in plan.gated:
            line, outs, missing = _beside(plan, runs, scores, v)
            parts.append(
                _section(
                    plan,
                    f"{v} against {plan.reference} (reported beside)",
                    outs,
                    line,
                    missing,
                    False,
                )
            )
    parts.append("![mean evaluation curves](learning_check.png)")
    return "\n\n".join(parts) + "\n"


def plot(plan: CheckPlan, runs: pd.DataFrame, path: Path) -> Path:
    """The mean eval curve of every variant with a +- std band (summarize's own curve)."""
    from matplotlib.figure import Figure

    from confounded_envs.benchmark.plots import draw_curve

    fig = Figure(figsize=(6.4, 4.0))
    ax = fig.subplots()
    for v in plan.variants:
        mine = runs[(runs["variant"] == v) & (runs["timesteps"] <= plan.budget)]
        if not mine.empty:
            draw_curve(ax, mine, v)
    ax.set(title=f"Learning check: {plan.task}, {plan.method}", xlabel="environment steps")
    ax.set_ylabel("evaluation return")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--plan", type=Path, default=PLAN, help="the learning-check plan (YAML)")
    p.add_argument("--root", type=Path, default=None, help="holds <variant>/<task>/... trees")
    p.add_argument("--out", type=Path, default=PLAN.with_name("learning_check.md"))
    p.add_argument("--no-plot", action="store_true", help="the markdown only")
    args = p.parse_args(argv)

    def body() -> int:
        plan = load_check_plan(args.plan, args.root)
        problems = protocol_problems(plan)
        if problems:
            raise UserError(
                f"the runs do not follow one protocol ({len(problems)} problems): "
                + " | ".join(problems)
                + "; rerun the odd runs under the plan's flags"
            )
        runs = load_runs(plan)
        md = report(plan, runs)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(md)
        if not args.no_plot and not runs.empty:
            plot(plan, runs, args.out.with_name("learning_check.png"))
        print(md)
        return 0

    return run_cli(body, PROG, resumable=False)


if __name__ == "__main__":
    raise SystemExit(main())
