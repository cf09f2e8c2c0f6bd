"""The levels a dataset can have, their SAC budgets or target returns, and the tasks
that are refused."""

from __future__ import annotations

import math
from collections.abc import Sequence

import gymnasium as gym

from confounded_envs.errors import UserError
from confounded_envs.registry import package_registry
from confounded_envs.wrappers.mask_observation import box_1d
from potentials.minari_io import ADROIT_DATASETS

__all__ = [
    "CollectRefused",
    "LEVEL_FRACTIONS",
    "TINY_LEVELS",
    "check_budgets",
    "check_target_returns",
    "recipe_version",
    "check_collectable",
    "default_budgets",
]

LEVEL_FRACTIONS = {"simple": 1 / 12, "medium": 1 / 3, "expert": 1.0}
# Tiny levels: action = scale * uniform(low, high); "tiny" cycles through the three.
TINY_LEVELS = {
    "tiny-random": (1.0,),
    "tiny-damped": (0.1,),
    "tiny-still": (0.02,),
    "tiny": (1.0, 0.1, 0.02),
}


class CollectRefused(UserError):
    """The task cannot be collected with this tool (the Adroit hands)."""


def check_collectable(base_id: str) -> None:
    """Refuse, before anything is written, a task this tool cannot collect.

    Raises:
        CollectRefused: the Adroit hands (SAC does not learn them from scratch here).
        UserError: an ID Gymnasium cannot make, or a task without a flat (1-D Box)
            observation or a continuous (Box) action space (SAC and the scripted
            random policies need one; the masks need the other).
    """
    if base_id in ADROIT_DATASETS:
        ids = ADROIT_DATASETS[base_id]
        raise CollectRefused(
            f"potentials.collect does not make {base_id} data: SAC does not learn the "
            "Adroit hand tasks from scratch at these budgets (sparse success, 24-30 "
            "actuated joints), so the levels would all be failures. Use the D4RL Adroit "
            f"datasets instead: {', '.join(ids)}. Where Minari's remote is reachable: "
            f"python -m potentials.collect --download {' '.join(ids)}"
        )
    try:
        env = gym.make(base_id)
    except gym.error.Error as e:  # NameNotFound ("Did you mean ..."), a missing dependency
        raise UserError(f"cannot make task {base_id!r}: {e}") from None
    try:
        box_1d(env.observation_space, base_id)
        if not isinstance(env.action_space, gym.spaces.Box):
            raise UserError(
                f"{base_id} has action space {env.action_space}, but collect's SAC and "
                "scripted random policies need a continuous (Box) action space."
            )
    finally:
        env.close()


def default_budgets(levels: Sequence[str], steps: int) -> list[int]:
    """One budget per level: simple/medium/expert are 1/12, 1/3, 1 of ``steps``; else linear."""
    if all(lv in LEVEL_FRACTIONS for lv in levels):
        return [max(1, round(steps * LEVEL_FRACTIONS[lv])) for lv in levels]
    return [round(steps * (i + 1) / len(levels)) for i in range(len(levels))]


def check_budgets(levels: Sequence[str], budgets: Sequence[int]) -> None:
    """One positive budget per level, strictly increasing (each level a later snapshot)."""
    if len(budgets) != len(levels):
        raise UserError(
            f"{len(levels)} levels {list(levels)} but {len(budgets)} budgets {list(budgets)}."
        )
    if any(b2 <= b1 for b1, b2 in zip(budgets, budgets[1:], strict=False)) or budgets[0] <= 0:
        raise UserError(
            f"budgets must be positive and increasing with the levels: {list(budgets)}."
        )


def check_target_returns(levels: Sequence[str], targets: Sequence[float]) -> None:
    """One finite target return per level, strictly increasing (each a later snapshot)."""
    if len(targets) != len(levels):
        raise UserError(
            f"{len(levels)} levels {list(levels)} but {len(targets)} target returns "
            f"{list(targets)}."
        )
    if any(not math.isfinite(t) for t in targets) or any(
        t2 <= t1 for t1, t2 in zip(targets, targets[1:], strict=False)
    ):
        raise UserError(
            f"target returns must be finite and increasing with the levels: {list(targets)}."
        )


def recipe_version(
    base_id: str,
    levels: Sequence[str],
    target_returns: Sequence[float] | None,
    recording_is_default: bool = True,
) -> int:
    """The dataset version these levels are: the registry recipe's if they are all its
    levels, in its order, at its targets, trained and recorded as it does (seed 0, SB3's
    learning_starts, 100,000 steps a level, the task's episode limit:
    ``recording_is_default``); else 0 (fixed budgets, targets or levels of one's own,
    another seed, warm-up or recording).

    Why all the levels: a level's recording seed depends on its place in the list, so a
    subset would record other episodes under the same ID."""
    task = package_registry().task(base_id)
    recipe = task.datasets if task else None
    if recipe is None or target_returns is None or not recording_is_default:
        return 0
    same = list(levels) == list(recipe.target_returns) and [
        float(t) for t in target_returns
    ] == list(recipe.target_returns.values())
    return recipe.version if same else 0
