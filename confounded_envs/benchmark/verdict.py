"""A pre-registered plan applied to the runs: the looks, the plan's verdict, the secondary
family, and their markdown (shown first by ``summarize --plan``).

At each look the primary comparison's exact (or Monte Carlo) permutation p of the
difference of means is compared with the look's nominal level, the O'Brien-Fleming
boundary ``z_k`` turned into ``1 - Phi(z_k)`` (twice that two-sided). The verdicts:
"stop: effect", "stop: futility (significantly worse)" (futility ``opposite``: the
primary crossed the boundary the other way), "stop: futility/no effect" (futility
``p_above``), "continue to stage k", "final: significant", "final: not significant".
The secondary family is tested at the look the plan stopped at (or, labelled interim,
at the look it has reached). A Monte Carlo p within :data:`MC_CLOSE` of its standard
errors from the level is flagged: there the random splits decide the look.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from confounded_envs.benchmark.compare import (
    NO_TEST,
    bootstrap_diff_ci,
    holm,
    permutation_test,
)
from confounded_envs.benchmark.config import DISPLAY, SummaryOptions
from confounded_envs.benchmark.markdown import METRIC_NAMES, md_table
from confounded_envs.benchmark.prereg import Comparison, Plan, missing_runs, seed_list
from confounded_envs.benchmark.sequential import boundaries, nominal_level
from confounded_envs.benchmark.stats import final_window_size, seed_stats
from confounded_envs.errors import UserError

__all__ = ["MC_CLOSE", "Look", "PlanResult", "apply_plan", "plan_markdown", "seeds_text"]

MC_CLOSE = 3.0
"""a Monte Carlo p within this many of its standard errors from the level is flagged"""

_OPPOSITE = {"greater": "less", "less": "greater"}


@dataclass(frozen=True)
class Look:
    """The primary comparison at one look (``stage`` is 1-based)."""

    stage: int
    n_arm: int
    n_other: int
    information: float
    boundary: float
    nominal: float
    diff: float
    diff_lo: float
    diff_hi: float
    p: float
    exact: bool
    verdict: str
    splits: int = 0
    """splits scored (all of them when exact; the Monte Carlo draws otherwise)"""
    p_opposite: float = math.nan
    """the p for the other direction, which futility ``opposite`` compares with the level"""
    opposite_level: float = math.nan
    """the level ``p_opposite`` is compared with: the nominal level at an interim look with
    futility ``opposite``, NaN where no rule reads it (the last look, other futility)"""
    p_above: float = math.nan
    """futility ``p_above``'s threshold for ``p`` at an interim look (NaN elsewhere)"""
    rci_lo: float = math.nan
    rci_hi: float = math.nan
    """the repeated confidence bound of the difference at this look's own level: in the
    primary's direction ``diff -/+ z_k SE`` (Welch's SE, the normal quantile), both sides
    two-sided; it excludes 0 about where the look's test rejects, unlike the bootstrap CI"""

    def _se(self, p: float) -> float:
        if self.exact or not self.splits or not math.isfinite(p):
            return 0.0
        return math.sqrt(p * (1 - p) / self.splits)

    @property
    def mc_se(self) -> float:
        """The Monte Carlo standard error of ``p`` (0 when exact)."""
        return self._se(self.p)

    @property
    def decided_by_draw(self) -> bool:
        """A Monte Carlo p so close to a level a rule of this look reads that another draw
        could flip the look: ``p`` against the nominal level, and at an interim look the
        futility rule's pair (``p_opposite`` against ``opposite_level``, or ``p`` against
        ``p_above``). Pairs no rule reads are not flagged."""
        pairs = ((self.p, self.nominal), (self.p_opposite, self.opposite_level),
                 (self.p, self.p_above))  # fmt: skip
        return not self.exact and any(
            math.isfinite(p) and math.isfinite(level) and abs(p - level) <= MC_CLOSE * self._se(p)
            for p, level in pairs
        )


@dataclass
class PlanResult:
    """The plan applied: its looks so far, its verdict, and what the next stage lacks."""

    plan: Plan
    looks: list[Look]
    verdict: str
    waiting: list[str] = field(default_factory=list)
    secondary: pd.DataFrame = field(default_factory=pd.DataFrame)


def _values(per_seed: pd.DataFrame, arm: str, seeds: tuple[int, ...], metric: str) -> np.ndarray:
    rows = per_seed[(per_seed["method"] == arm) & per_seed["seed"].isin(seeds)]
    return rows[metric].to_numpy(dtype=np.float64)


def _verdict(plan: Plan, k: int, p: float, p_opposite: float, nominal: float) -> str:
    last = k == len(plan.stages) - 1
    # The level came back from z through Phi: 1 - Phi(z_0.95) is 0.05 less ~1e-15, and
    # an exact p of 1/20 must still meet it.
    nominal *= 1 + 1e-9
    if p <= nominal:
        return "final: significant" if last else "stop: effect"
    if last:
        return "final: not significant"
    if plan.futility == "opposite" and p_opposite <= nominal:
        return "stop: futility (significantly worse)"
    if isinstance(plan.futility, float) and p > plan.futility:
        return "stop: futility/no effect"
    return f"continue to stage {k + 2}"


def _look(plan: Plan, per_seed: pd.DataFrame, k: int, z: float, opts: SummaryOptions) -> Look:
    c, seeds = plan.primary, plan.stages[k]
    a = _values(per_seed, c.arm, seeds[c.arm], c.metric)
    b = _values(per_seed, c.other, seeds[c.other], c.metric)
    perm = permutation_test(a, b, seed=opts.seed)
    nominal = float(nominal_level(z, plan.sides))
    p = perm.p(c.alternative)
    p_opp = perm.p(_OPPOSITE.get(c.alternative, "two-sided"))
    lo, hi = bootstrap_diff_ci(a, b, opts.reps, opts.confidence, opts.seed)
    interim = k < len(plan.stages) - 1
    diff = float(a.mean() - b.mean())
    rci = _repeated_bound(diff, a, b, float(z), c.alternative)
    return Look(
        k + 1, len(a), len(b), float(plan.information()[k]), float(z), nominal,
        diff, lo, hi, p, perm.exact, _verdict(plan, k, p, p_opp, nominal),
        perm.n_splits, p_opp,
        opposite_level=nominal if interim and plan.futility == "opposite" else math.nan,
        p_above=plan.futility if interim and isinstance(plan.futility, float) else math.nan,
        rci_lo=rci[0], rci_hi=rci[1],
    )  # fmt: skip


def _repeated_bound(
    diff: float, a: np.ndarray, b: np.ndarray, z: float, alternative: str
) -> tuple[float, float]:
    """``diff -/+ z SE`` (Welch's SE, ddof 1), open on the side the test does not look at:
    the repeated confidence bound of a group-sequential look (Jennison and Turnbull,
    ch. 9), a normal approximation that covers less than its level at few seeds."""
    se = math.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b))
    lo = -math.inf if alternative == "less" else diff - z * se
    hi = math.inf if alternative == "greater" else diff + z * se
    return lo, hi


def _secondary(
    plan: Plan, per_seed: pd.DataFrame, stage: int, opts: SummaryOptions
) -> pd.DataFrame:
    """The secondary family at look ``stage`` (0-based), Holm-adjusted in the plan's order."""
    rows = []
    for c in plan.secondary:
        a = _values(per_seed, c.arm, plan.stages[stage][c.arm], c.metric)
        b = _values(per_seed, c.other, plan.stages[stage][c.other], c.metric)
        row: dict[str, Any] = {"comparison": c.name, "metric": c.metric}
        row["alternative"] = c.alternative
        row.update({"n_arm": len(a), "n_other": len(b), "diff": float(a.mean() - b.mean())})
        if min(len(a), len(b)) >= 2:
            row["diff_lo"], row["diff_hi"] = bootstrap_diff_ci(
                a, b, opts.reps, opts.confidence, opts.seed
            )
            row["p"] = permutation_test(a, b, seed=opts.seed).p(c.alternative)
        rows.append(row)
    out = pd.DataFrame(rows, columns=["comparison", "metric", "alternative", "n_arm", "n_other",
                                      "diff", "diff_lo", "diff_hi", "p"])  # fmt: skip
    # An untestable member counts as p = 1, so the family keeps its registered size m
    # (dropping it would adjust less than the plan said); it is still reported untested.
    untested = ~np.isfinite(out["p"].to_numpy(dtype=np.float64))
    family = np.where(untested, 1.0, out["p"].to_numpy(dtype=np.float64))
    out["holm_p"] = np.where(untested, np.nan, holm(family)) if len(out) else []
    out["result"] = [
        NO_TEST
        if not np.isfinite(p)
        else "significant"
        if p <= plan.secondary_alpha
        else "not significant"
        for p in out["holm_p"]
    ]
    return out


def apply_plan(plan: Plan, evals: pd.DataFrame, opts: SummaryOptions) -> PlanResult:
    """Apply ``plan`` to all the evaluations on disk (not cut at the budget).

    Raises:
        UserError: the runs do not match the plan's first look: the message lists every
            missing arm and seed and every run short of the budget.
    """
    problems = missing_runs(plan, evals, 0)
    if problems:
        stage = " at stage 1" if len(plan.stages) > 1 else ""
        raise UserError(
            f"{plan.path}: the runs on disk do not match the plan{stage} (every run must reach "
            f"{plan.budget_steps:,} steps): {'; '.join(problems)}. Run what is missing, or "
            "pass the results tree that holds it"
        )
    per_seed = seed_stats(evals[evals["timesteps"] <= plan.budget_steps], opts.window)
    per_seed = per_seed[per_seed["env"] == plan.env]
    z = boundaries(plan.boundaries, plan.information(), plan.alpha, plan.sides)
    looks: list[Look] = []
    waiting: list[str] = []
    for k in range(len(plan.stages)):
        if k and (waiting := missing_runs(plan, evals, k)):
            break  # the plan continues, and its next stage is not all there yet
        looks.append(_look(plan, per_seed, k, z[k], opts))
        if not looks[-1].verdict.startswith("continue"):
            break
    secondary = _secondary(plan, per_seed, len(looks) - 1, opts)
    return PlanResult(plan, looks, looks[-1].verdict, waiting, secondary)


# -- markdown ------------------------------------------------------------------------------
def _name(c: Comparison | str) -> str:
    arm, other = (c.arm, c.other) if isinstance(c, Comparison) else c.split(" - ")
    return f"{DISPLAY.get(arm, arm)} − {DISPLAY.get(other, other)}"


def _diff_cell(diff: float, lo: float, hi: float) -> str:
    return f"{diff:.1f}" if not np.isfinite(lo) else f"{diff:.1f} [{lo:.1f}, {hi:.1f}]"


def _bound_cell(lo: float, hi: float) -> str:
    if not (math.isfinite(lo) or math.isfinite(hi)):
        return "-"
    if not math.isfinite(hi):
        return f">= {lo:.1f}"
    if not math.isfinite(lo):
        return f"<= {hi:.1f}"
    return f"[{lo:.1f}, {hi:.1f}]"


def _looks_md(result: PlanResult, pct: int) -> str:
    header = ["Look", "Seeds (arm vs other)", "Information", "z boundary", "Nominal level",
              f"Difference [{pct}% bootstrap CI]", "Repeated bound", "Permutation p",
              "Verdict"]  # fmt: skip
    rows = []
    for lk in result.looks:
        how = "exact" if lk.exact else f"MC, {lk.splits:,} splits, SE {lk.mc_se:.4f}"
        rows.append(
            [str(lk.stage), f"{lk.n_arm} vs {lk.n_other}", f"{lk.information:.2f}",
             f"{lk.boundary:.3f}", f"{lk.nominal:.4f}", _diff_cell(lk.diff, lk.diff_lo, lk.diff_hi),
             _bound_cell(lk.rci_lo, lk.rci_hi), f"{lk.p:.4f} ({how})", lk.verdict]
        )  # fmt: skip
    return md_table(header, rows)


def _secondary_md(result: PlanResult) -> str:
    plan, sec = result.plan, result.secondary
    if sec.empty:
        return ""
    rows = [
        [_name(r["comparison"]), METRIC_NAMES.get(r["metric"], r["metric"]), r["alternative"],
         f"{r['n_arm']} vs {r['n_other']}", _diff_cell(r["diff"], r["diff_lo"], r["diff_hi"]),
         "-" if not np.isfinite(r["p"]) else f"{r['p']:.4f}",
         "-" if not np.isfinite(r["holm_p"]) else f"{r['holm_p']:.4f}",
         r["result"]]
        for _, r in sec.iterrows()
    ]  # fmt: skip
    header = ["Comparison", "Metric", "Alternative", "Seeds", "Difference [CI]",
              "Permutation p", "Holm p", "Result"]  # fmt: skip
    look = len(result.looks)
    interim = result.verdict.startswith("continue")
    title = f"Secondary family, at look {look}" + (" (interim)" if interim else "")
    note = (
        " **Interim:** the plan reports this family at the look it stops at; these rows are "
        "not the plan's result."
        if interim
        else ""
    )
    return (
        f"### {title}\n\nIn the plan's order (Holm's adjustment does not depend on it); "
        f"significant where the adjusted p <= {plan.secondary_alpha:g}.{note}\n\n"
        + md_table(header, rows)
    )


def plan_markdown(result: PlanResult, opts: SummaryOptions) -> str:
    """The pre-registered section: the plan, its looks and verdict, the secondary family."""
    plan, c = result.plan, result.plan.primary
    pct = int(round(opts.confidence * 100))
    design = "one look"
    if len(plan.stages) > 1:
        spending = " (Lan-DeMets alpha spending)" if plan.boundaries == "obrien-fleming" else ""
        design = f"{len(plan.stages)} looks, {plan.boundaries} boundaries{spending}"
    futility = ""
    if plan.futility == "opposite":
        futility = "; futility: crossing the boundary the other way at an interim look"
    elif isinstance(plan.futility, float):
        futility = f"; futility: the primary's p above {plan.futility:g} at an interim look"
    head = (
        f"## Pre-registered analysis: {plan.name}\n\n"
        f"Plan `{plan.path}`: {plan.env}, budget {plan.budget_steps:,} steps, evaluations "
        f"every {plan.eval_every:,}. Primary: {METRIC_NAMES.get(c.metric, c.metric)}"
        f"{_window_text(plan) if c.metric == 'final_window' else ''}, "
        f"{_name(c)}, {c.alternative}, alpha {plan.alpha:g}; {design}{futility}. Each look "
        "compares the permutation p of the difference of means with its nominal level "
        f"(1 - Phi(z), twice that two-sided). The {pct}% bootstrap CI (percentile, two-sided, "
        "not adjusted for the looks) describes the difference; it is not the test, and a "
        "final p between the two-sided and the one-sided level is significant beside a CI "
        "that holds 0. The repeated bound, the difference minus z times Welch's SE in the "
        "primary's direction (a normal approximation, which covers less than its level at "
        "few seeds), is the one that matches the look's level. A difference after an early "
        "stop for effect is biased upward: the stop selected it. Monte Carlo p's and the "
        f"bootstrap are seeded: the same with the same numpy (here {np.__version__})."
    )
    verdict = f"**Verdict of the plan: {result.verdict}.**"
    close = [lk.stage for lk in result.looks if lk.decided_by_draw]
    if close:
        verdict += (
            f" Look {', '.join(map(str, close))}: the Monte Carlo p is within {MC_CLOSE:g} "
            "standard errors of its level, so the random splits (seeded) decide it; read "
            "it as on the boundary."
        )
    if result.waiting:
        nxt = len(result.looks) + 1
        verdict += f" Stage {nxt} still lacks: {'; '.join(result.waiting)}."
    seeds = "\n".join(f"- look {k + 1}: {seeds_text(plan, k)}" for k in range(len(result.looks)))
    parts = [head, _looks_md(result, pct), "Seeds at each look:\n\n" + seeds, verdict]
    parts.append(_secondary_md(result))
    return "\n\n".join(p for p in parts if p) + "\n"


def _window_text(plan: Plan) -> str:
    n = plan.budget_steps // plan.eval_every
    k = final_window_size(n)
    first = plan.budget_steps - (k - 1) * plan.eval_every
    return f" (here the last {k} of {n}: steps {first:,} to {plan.budget_steps:,})"


def seeds_text(plan: Plan, stage: int) -> str:
    """The seeds of every arm at a look, for captions and messages."""
    return "; ".join(f"{a} {seed_list(s)}" for a, s in plan.stages[stage].items())
