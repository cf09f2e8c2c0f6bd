"""The episode cache of the work dir: a recorded level is not recorded again on a rerun.

``episodes_<level>_<budget>.npz`` holds the episodes flattened, plus ``want`` (what was
asked: steps, episodes, seed, budget); a cache made for other settings is ignored.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from potentials.atomic import replaced_via

__all__ = ["load_episodes", "save_episodes"]

_FIELDS = ("actions", "rewards", "terminations", "truncations")


def save_episodes(path: Path, eps: list[dict], want: dict[str, Any]) -> None:
    """Write ``eps`` to ``path`` (via a ``.tmp.npz`` and a rename)."""
    # np.savez appends ".npz" to a name without it: the tmp name keeps it.
    arrays: dict[str, Any] = {
        "lengths": np.array([len(e["rewards"]) for e in eps]),
        "seeds": np.array([e["seed"] for e in eps]),
        "observations": np.concatenate([e["observations"] for e in eps]),
        **{k: np.concatenate([e[k] for e in eps]) for k in _FIELDS},
        "want": json.dumps(want, sort_keys=True),
    }
    with replaced_via(path, path.with_name(path.stem + ".tmp.npz")) as tmp:
        np.savez(tmp, **arrays)


def load_episodes(path: Path, want: dict[str, Any]) -> list[dict] | None:
    """The cached episodes, or None when there is no cache for exactly ``want``."""
    if not path.is_file():
        return None
    z = np.load(path)
    if str(z["want"]) != json.dumps(want, sort_keys=True):
        return None
    eps, s, so = [], 0, 0
    for k, T in enumerate(z["lengths"]):
        ep = {f: z[f][s : s + T] for f in _FIELDS}
        eps.append(
            {"observations": z["observations"][so : so + T + 1], **ep, "seed": int(z["seeds"][k])}
        )
        s, so = s + T, so + T + 1
    return eps
