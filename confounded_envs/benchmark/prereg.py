"""Pre-registered plans: the YAML file, its checks, and the runs on disk it needs.

A plan names one env, its arms and their seeds, the budget and evaluation cadence, ONE
primary comparison (arm, other arm, metric, alternative, alpha), an ordered secondary
family (Holm), and optionally a group-sequential design (stages of seeds and
O'Brien-Fleming boundaries). The schema is in ``docs/benchmark.md`` ("Pre-registered
plans"); :mod:`~confounded_envs.benchmark.verdict` applies a plan to the runs.

Every mistake in a plan file is a :class:`~confounded_envs.errors.UserError` naming the
file and line: a YAML error, an unknown key, an unknown arm, a bad value.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml

from confounded_envs.benchmark import config
from confounded_envs.benchmark.compare import COMPARED
from confounded_envs.benchmark.sequential import BOUNDARIES
from confounded_envs.benchmark.stats import place_full_runs
from confounded_envs.errors import UserError, is_int, is_number

__all__ = [
    "ALTERNATIVES",
    "Comparison",
    "Plan",
    "load_plan",
    "missing_runs",
    "run_gaps",
    "seed_list",
]

ALTERNATIVES = ("greater", "less", "two-sided")
FUTILITY = ("opposite",)  # or a mapping {p_above: P}
# Keys a plan may hold for its readers (the power analysis, the protocol, what a
# failed learning check changes): kept in the file, not interpreted.
FREE_KEYS = ("committed", "question", "notes", "power_analysis", "protocol", "contingencies")
TOP_KEYS = (
    *("name", "env", "budget_steps", "eval_every", "eval_episodes", "arms", "primary"),
    *("secondary", "design", *FREE_KEYS),
)
PRIMARY_KEYS = ("comparison", "metric", "alternative", "alpha")
SECONDARY_KEYS = ("alpha", "comparisons")
DESIGN_KEYS = ("boundaries", "stages", "futility")


@dataclass(frozen=True)
class Comparison:
    """``arm - other`` on ``metric``, tested for ``alternative`` (``greater``: arm above)."""

    arm: str
    other: str
    metric: str
    alternative: str

    @property
    def name(self) -> str:
        return f"{self.arm} - {self.other}"


@dataclass(frozen=True)
class Plan:
    """A validated plan file.

    Attributes:
        stages: the seeds of every arm at each look (cumulative); one stage without a
            design (the seeds of ``arms``).
        futility: ``None``, ``"opposite"`` (stop at an interim look when the primary
            crosses its boundary the other way) or a float (stop at an interim look when
            the primary's p is above it).
    """

    path: Path
    name: str
    env: str
    budget_steps: int
    eval_every: int
    eval_episodes: int | None
    arms: dict[str, tuple[int, ...]]
    primary: Comparison
    alpha: float
    secondary: tuple[Comparison, ...]
    secondary_alpha: float
    stages: tuple[dict[str, tuple[int, ...]], ...]
    boundaries: str
    futility: str | float | None

    @property
    def eval_settings(self) -> dict[str, int]:
        """How the plan's runs must evaluate (``eval_every``, and ``eval_episodes`` where
        the plan fixes it): one owner for what ``summarize --plan`` and
        ``install_refits`` check in a run's config."""
        wanted = {"eval_every": self.eval_every, "eval_episodes": self.eval_episodes}
        return {k: v for k, v in wanted.items() if v is not None}

    @property
    def sides(self) -> int:
        return 2 if self.primary.alternative == "two-sided" else 1

    def information(self) -> np.ndarray:
        """The primary comparison's information fraction at each look: ``1 / (1/n_a + 1/n_b)``
        (a difference of two means' inverse variance, up to the common variance)."""
        a, b = self.primary.arm, self.primary.other
        info = np.array([1 / (1 / len(s[a]) + 1 / len(s[b])) for s in self.stages])
        return info / info[-1]


# -- YAML with line numbers ---------------------------------------------------------------
class _Map(dict):
    """A YAML mapping that remembers its line and its keys' lines (1-based)."""

    line: int = 0
    key_lines: dict[Any, int]


class _Loader(yaml.SafeLoader):
    """SafeLoader whose mappings are :class:`_Map` and refuse duplicate keys."""


def _mapping(loader: _Loader, node: yaml.MappingNode) -> _Map:
    loader.flatten_mapping(node)
    out = _Map()
    out.line, out.key_lines = node.start_mark.line + 1, {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        line = key_node.start_mark.line + 1
        if key in out.key_lines:
            raise UserError(f"{loader.name}, line {line}: {key!r} appears twice")
        out[key], out.key_lines[key] = loader.construct_object(value_node, deep=True), line
    return out


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping)


def _read_yaml(path: Path) -> _Map:
    try:
        text = path.read_text()
    except OSError as e:
        raise UserError(f"{path}: cannot read the plan ({e.strerror})") from None
    loader = _Loader(text)
    loader.name = str(path)
    try:
        data = loader.get_single_data()
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        where = f", line {mark.line + 1}" if mark else ""
        raise UserError(f"{path}{where}: not valid YAML ({e.problem or e.context})") from None
    finally:
        loader.dispose()
    if not isinstance(data, _Map):
        raise UserError(f"{path}, line 1: a plan is a YAML mapping (name:, env:, arms:, ...)")
    return data


# -- checks ------------------------------------------------------------------------------
class _Where:
    """Names the file and line of a mapping's key in error messages."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __call__(self, m: _Map, key: Any = None) -> str:
        line = m.key_lines.get(key, m.line) if key is not None else m.line
        return f"{self.path}, line {line}"


def _keys(m: Any, allowed: tuple[str, ...], what: str, at: _Where, parent: _Map, key: str) -> _Map:
    if not isinstance(m, _Map):
        raise UserError(f"{at(parent, key)}: {what} must be a mapping")
    for k in m:
        if k not in allowed:
            raise UserError(
                f"{at(m, k)}: unknown key {k!r} in {what}; allowed: {', '.join(allowed)}"
            )
    return m


def _required(m: _Map, key: str, what: str, at: _Where) -> Any:
    if key not in m:
        raise UserError(f"{at(m)}: {what} needs {key!r}")
    return m[key]


def _positive_int(m: _Map, key: str, at: _Where) -> int:
    v = m[key]
    if not is_int(v) or v <= 0:
        raise UserError(f"{at(m, key)}: {key} must be a positive whole number, got {v!r}")
    return int(v)


def _alpha(m: _Map, key: str, at: _Where) -> float:
    v = m[key]
    if not is_number(v) or not 0 < v < 1:
        raise UserError(f"{at(m, key)}: {key} must be a number in (0, 1), got {v!r}")
    return float(v)


def _arm(name: Any, m: _Map, key: Any, at: _Where) -> str:
    if name not in config.ARMS:
        raise UserError(f"{at(m, key)}: unknown arm {name!r}; choose from {', '.join(config.ARMS)}")
    return str(name)


def _seeds(v: Any, m: _Map, key: Any, at: _Where) -> tuple[int, ...]:
    """A count ``n`` (seeds 0..n-1) or a list of distinct seeds."""
    if is_int(v) and v > 0:
        return tuple(range(v))
    if isinstance(v, list) and v and all(is_int(s) and s >= 0 for s in v) and len(set(v)) == len(v):
        return tuple(sorted(v))
    raise UserError(
        f"{at(m, key)}: seeds of {key!r} must be a count (10: seeds 0-9) or a list of "
        f"distinct seeds ([0, 3, 7]), got {v!r}"
    )


def _comparison(spec: Any, m: _Map, key: Any, at: _Where, arms: dict, defaults: dict) -> Comparison:
    """``"a - b"`` (defaults for the rest) or ``{comparison, metric, alternative}`` (the
    primary's mapping, which also holds its ``alpha``, is checked by the caller)."""
    fields = dict(defaults)
    if isinstance(spec, _Map):
        if key != "primary":
            _keys(spec, ("comparison", "metric", "alternative"), "a comparison", at, m, key)
        fields.update(spec)
        m, key = spec, "comparison"
    else:
        fields["comparison"] = spec
    text = fields.get("comparison")
    parts = text.split(" - ") if isinstance(text, str) else []
    if len(parts) != 2:
        raise UserError(
            f"{at(m, key)}: a comparison is 'ARM - OTHER' (spaces around -), got {text!r}"
        )
    a, b = (_arm(p.strip(), m, key, at) for p in parts)
    for arm in (a, b):
        if arm not in arms:
            raise UserError(
                f"{at(m, key)}: {arm!r} is not one of the plan's arms ({', '.join(arms)})"
            )
    if fields.get("metric") not in COMPARED:
        raise UserError(
            f"{at(m, key)}: metric must be one of {', '.join(COMPARED)}, "
            f"got {fields.get('metric')!r}"
        )
    if fields.get("alternative") not in ALTERNATIVES:
        raise UserError(
            f"{at(m, key)}: alternative must be one of {', '.join(ALTERNATIVES)}, "
            f"got {fields.get('alternative')!r}"
        )
    return Comparison(a, b, str(fields["metric"]), str(fields["alternative"]))


def _stages(data: _Map, arms: dict[str, tuple[int, ...]], at: _Where) -> tuple[dict, ...]:
    """Cumulative seeds per look; an arm a stage does not name keeps its seeds."""
    design = data.get("design")
    if design is None:
        return (dict(arms),)
    stages = _required(design, "stages", "design", at)
    if not isinstance(stages, list) or not stages:
        raise UserError(f"{at(design, 'stages')}: stages must be a list of arm: seeds mappings")
    out: list[dict[str, tuple[int, ...]]] = []
    for i, stage in enumerate(stages, start=1):
        if not isinstance(stage, _Map):
            raise UserError(f"{at(design, 'stages')}: stage {i} must be a mapping arm: seeds")
        seeds = dict(out[-1]) if out else {}
        for arm, v in stage.items():
            if _arm(arm, stage, arm, at) not in arms:
                raise UserError(f"{at(stage, arm)}: {arm!r} is not one of the plan's arms")
            seeds[arm] = _seeds(v, stage, arm, at)
            if out and arm in out[-1] and not set(out[-1][arm]) <= set(seeds[arm]):
                raise UserError(
                    f"{at(stage, arm)}: stage {i} drops seeds of {arm!r}: stages add seeds"
                )
        if i == 1 and (unnamed := [a for a in arms if a not in seeds]):
            # Nothing to keep at the first look: an arm left out would be missing from it
            # (its comparisons could not be tested there).
            raise UserError(
                f"{at(design, 'stages')}: stage 1 must name every arm of 'arms'; it leaves "
                f"out {', '.join(map(repr, unnamed))}"
            )
        out.append(seeds)
    if out[-1] != arms:
        raise UserError(
            f"{at(design, 'stages')}: the last stage's seeds must be those of 'arms' "
            f"(last stage {_seed_text(out[-1])}; arms {_seed_text(arms)})"
        )
    return tuple(out)


def _futility(design: _Map | None, sides: int, at: _Where) -> str | float | None:
    rule = design.get("futility") if design is not None else None
    if rule is None:
        return None
    assert design is not None
    if rule == "opposite" and sides == 1:
        return "opposite"
    if isinstance(rule, _Map):
        _keys(rule, ("p_above",), "futility", at, design, "futility")
        return _alpha(rule, "p_above", at)
    raise UserError(
        f"{at(design, 'futility')}: futility is 'opposite' (one-sided primaries only) or "
        f"{{p_above: P}}, got {rule!r}"
    )


def _secondary(data: _Map, arms: dict, primary: Comparison, alpha: float, at: _Where) -> tuple:
    sec = data.get("secondary")
    if sec is None:
        return (), alpha
    sec = _keys(sec, SECONDARY_KEYS, "secondary", at, data, "secondary")
    sec_alpha = _alpha(sec, "alpha", at) if "alpha" in sec else alpha
    items = sec.get("comparisons", [])
    if not isinstance(items, list):
        raise UserError(f"{at(sec, 'comparisons')}: comparisons must be a list")
    defaults = {"metric": primary.metric, "alternative": primary.alternative}
    family = tuple(_comparison(c, sec, "comparisons", at, arms, defaults) for c in items)
    return family, sec_alpha


def load_plan(path: str | Path) -> Plan:
    """Read and check a plan file (schema: ``docs/benchmark.md``, "Pre-registered plans").

    Raises:
        UserError: naming the file and line of a YAML error, an unknown key or arm, a
            missing key or a bad value.
    """
    path = Path(path)
    at = _Where(path)
    data = _keys(_read_yaml(path), TOP_KEYS, "a plan", at, _Map(), "")
    for key in ("name", "env", "budget_steps", "eval_every", "arms", "primary"):
        _required(data, key, "a plan", at)
    arms_map = _keys(data["arms"], config.ARMS, "arms", at, data, "arms")
    arms = {_arm(a, arms_map, a, at): _seeds(v, arms_map, a, at) for a, v in arms_map.items()}
    prim = _keys(data["primary"], PRIMARY_KEYS, "primary", at, data, "primary")
    for key in PRIMARY_KEYS:
        _required(prim, key, "primary", at)
    primary = _comparison(prim, data, "primary", at, arms, {})
    alpha = _alpha(prim, "alpha", at)
    design = data.get("design")
    if design is not None:
        _keys(design, DESIGN_KEYS, "design", at, data, "design")
    where = design if design is not None else data  # the line of a design error
    kind = design.get("boundaries", BOUNDARIES[0]) if design is not None else BOUNDARIES[0]
    if kind not in BOUNDARIES:
        raise UserError(
            f"{at(where, 'boundaries')}: boundaries must be one of {', '.join(BOUNDARIES)}"
        )
    secondary, sec_alpha = _secondary(data, arms, primary, alpha, at)
    episodes = _positive_int(data, "eval_episodes", at) if "eval_episodes" in data else None
    plan = Plan(
        path, str(data["name"]), str(data["env"]), _positive_int(data, "budget_steps", at),
        _positive_int(data, "eval_every", at), episodes, arms, primary, alpha, secondary,
        sec_alpha, _stages(data, arms, at), str(kind),
        _futility(design, 2 if primary.alternative == "two-sided" else 1, at),
    )  # fmt: skip
    if plan.budget_steps % plan.eval_every:
        raise UserError(
            f"{at(data, 'budget_steps')}: budget_steps ({plan.budget_steps:,}) must be a "
            f"multiple of eval_every ({plan.eval_every:,}), so that an evaluation falls on it"
        )
    if len(plan.stages) > 1 and np.any(np.diff(plan.information()) <= 0):
        raise UserError(
            f"{at(where, 'stages')}: every stage must add seeds to {primary.arm!r} or "
            f"{primary.other!r}: a look without new information tests nothing new"
        )
    return plan


# -- the runs on disk -----------------------------------------------------------------------
def seed_list(seeds: tuple[int, ...] | list[int]) -> str:
    """``(0, 1, 2, 5)`` -> ``"0-2, 5"``."""
    out: list[str] = []
    run: list[int] = []
    for s in sorted(seeds):
        if run and s == run[-1] + 1:
            run.append(s)
            continue
        if run:
            out.append(f"{run[0]}-{run[-1]}" if len(run) > 2 else ", ".join(map(str, run)))
        run = [s]
    if run:
        out.append(f"{run[0]}-{run[-1]}" if len(run) > 2 else ", ".join(map(str, run)))
    return ", ".join(out)


def _seed_text(seeds: dict[str, tuple[int, ...]]) -> str:
    return "; ".join(f"{a}: {seed_list(s)}" for a, s in seeds.items())


def run_gaps(
    label: str, runs: pd.DataFrame, seeds: tuple[int, ...], budget: int, every: int
) -> list[str]:
    """What the runs of one arm lack: seeds without a run, runs short of ``budget``, runs
    whose evaluations are not at every ``every`` steps up to it. ``runs``: seed and
    timesteps of all the arm's evaluations (not cut at the budget: the last step shows
    how far a run is)."""
    have = set(runs["seed"])
    absent = [s for s in seeds if s not in have]
    if len(absent) == len(seeds):
        return [f"{label}: no runs (seeds {seed_list(seeds)})"]
    problems = []
    if absent:
        many = len(absent) > 1
        lack = f"seeds {seed_list(absent)} have no runs" if many else f"seed {absent[0]} has no run"
        problems.append(f"{label}: {lack}")
    expected = np.arange(every, budget + 1, every)
    for seed in sorted(set(seeds) - set(absent)):
        steps = runs.loc[runs["seed"] == seed, "timesteps"].to_numpy()
        if steps.max() < budget:
            problems.append(f"{label} seed {seed}: at {steps.max():,} of {budget:,} steps")
        elif not np.array_equal(steps[steps <= budget], expected):
            problems.append(
                f"{label} seed {seed}: its evaluations are not every {every:,} steps up to "
                f"{budget:,}"
            )
    return problems


def missing_runs(plan: Plan, evals: pd.DataFrame, stage: int) -> list[str]:
    """What the runs on disk lack for look ``stage`` (0-based): one item per arm or run
    (see :func:`run_gaps`); ``evals`` are all evaluations, not cut at the budget."""
    mine = place_full_runs(evals)  # full runs live under the base task
    mine = mine[mine["env"] == plan.env]
    problems = []
    for arm, seeds in plan.stages[stage].items():
        runs = mine[mine["method"] == arm]
        problems += run_gaps(arm, runs, seeds, plan.budget_steps, plan.eval_every)
    return problems
