"""Model cards: one markdown file per checkpoint, with YAML front matter.

    python -m potentials.checkpoint_report --cards DIR [--data sample]

writes ``DIR/<env_id>/<method>.md`` for every checkpoint of the registry. The front
matter (machine-readable, as Hugging Face model cards have it) holds the env, the
method, the datasets, the hyperparameters, the hashes, the license, the library
versions of the fit and its cost in CPU-hours on which machine ("not recorded" for
checkpoints made before they were) and,
where data was found, the informativeness statistics and verdict
(:mod:`potentials.informativeness`). The body says how to use it and what it is not.
"""

from __future__ import annotations

import math
from importlib.metadata import PackageNotFoundError, metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

if TYPE_CHECKING:
    from potentials.checkpoint_report import Measured

__all__ = ["NOT_RECORDED", "card_front_matter", "card_text", "write_card"]

NOT_RECORDED = "not recorded"
WHAT = {
    "causal": "the paper's causal upper bound on the value of the confounded task "
    "(Algorithm 1): an optimistic value, at least the return-to-go where it is sound",
    "cql": "a conservative value (CQL): a pessimistic estimate of the behaviour data's value",
    "trex": "a learned reward (T-REX), ranked by the datasets' levels; not a value",
}


def _license() -> str:
    try:
        return metadata("confounded-envs")["License-Expression"] or NOT_RECORDED
    except (PackageNotFoundError, KeyError):
        return NOT_RECORDED


def _finite(x: float | None) -> float | None:
    return None if x is None or math.isnan(x) else round(float(x), 4)


def _informativeness(m: Measured | None) -> dict[str, Any] | str:
    if m is None or m.stats is None:
        return "no data"
    s = m.stats
    out: dict[str, Any] = {
        "data": m.data_label,
        "tightness": _finite(s.tightness),
        "spread": _finite(s.spread),
        "spearman": _finite(s.spearman),
        "spearman_away_from_falls": _finite(s.spearman_away),
    }
    if m.verdict is not None:
        out["verdict"] = m.verdict
    return out


def _cost(cost: dict[str, Any] | None) -> dict[str, Any] | str:
    """The fit's CPU-hours, wall hours, threads and machine (new fits record them)."""
    if not cost:
        return NOT_RECORDED
    hours = cost.get("cpu_hours")
    wall = cost.get("wall_s")
    return {
        "cpu_hours": NOT_RECORDED if hours is None else round(hours, 3),
        "wall_hours": NOT_RECORDED if wall is None else round(wall / 3600, 3),
        "torch_threads": cost.get("torch_threads"),
        "machine": cost.get("machine"),
    }


def card_front_matter(meta: dict[str, Any], entry: Any, m: Measured | None) -> dict[str, Any]:
    """The card's YAML front matter, from the checkpoint's JSON and its registry entry."""
    return {
        "env_id": meta["env_id"],
        "base_id": meta["base_id"],
        "hidden_dims": meta["mask"],
        "method": meta["method"],
        "datasets": meta.get("datasets", []),
        "gamma": meta["gamma"],
        "hyperparameters": meta.get("hyperparameters", {}),
        "n_transitions": meta.get("metrics", {}).get("n_transitions"),
        "weights_sha256": entry.sha256 or meta.get("weights_sha256"),
        "metadata_sha256": entry.metadata_sha256,
        "license": _license(),
        "package_version": meta.get("package_version") or NOT_RECORDED,
        "created": meta.get("created") or NOT_RECORDED,
        "library_versions": meta.get("versions") or NOT_RECORDED,
        "fit_cost": _cost(meta.get("metrics", {}).get("cost")),
        "informativeness": _informativeness(m),
    }


def card_text(meta: dict[str, Any], entry: Any, m: Measured | None) -> str:
    front = card_front_matter(meta, entry, m)
    env_id, method = front["env_id"], front["method"]
    info = front["informativeness"]
    verdict = info.get("verdict") if isinstance(info, dict) else None
    lines = [
        "---",
        yaml.safe_dump(front, sort_keys=False, width=100).rstrip(),
        "---",
        "",
        f"# `{env_id}` / {method}",
        "",
        f"A potential for reward shaping on `{env_id}` ({front['base_id']} with observation "
        f"dims {front['hidden_dims']} hidden): {WHAT.get(method, method)}.",
        "",
        "```python",
        "import gymnasium as gym",
        "import confounded_envs  # noqa: F401",
        f'env = gym.make("{env_id}", shaping="{method}")',
        "```",
        "",
        f"Fitted on {', '.join(f'`{d}`' for d in front['datasets']) or 'unrecorded data'} "
        f"({front['n_transitions'] or '?'} transitions), gamma {front['gamma']}.",
    ]
    if verdict is not None:
        lines += ["", f"Informativeness verdict on {info['data']}: **{verdict}** "
                      "(docs/checkpoints.md gives the rule)."]  # fmt: skip
    lines += [
        "",
        "Limits: fitted at a smaller budget than the paper's (see `hyperparameters`); a "
        "bound near its ceiling passes the soundness check almost by construction, so read "
        "the informativeness before relying on it. Shaping changes the learner's reward, "
        "not the evaluation: report `info['original_return']`.",
        "",
    ]
    return "\n".join(lines)


def write_card(directory: Path, meta: dict[str, Any], entry: Any, m: Measured | None) -> Path:
    """Write ``directory/<env_id>/<method>.md``; its path."""
    path = Path(directory) / meta["env_id"] / f"{meta['method']}.md"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(card_text(meta, entry, m))
    return path
