"""The names of the datasets ``potentials.collect`` makes: ``confounded/<name>/<level>-v<N>``.

``<name>`` is the task's short name in ``registry.yaml`` (``hopper``, ``halfcheetah``, ...)
and ``<N>`` the data version: the task's recipe (``datasets:``) names the current one
for its levels; the tiny data and levels of one's own are ``-v0``. Strings only: this
module imports neither minari nor torch (``potentials.minari_io`` finds and writes the
datasets themselves).

Example:
    >>> dataset_id("Hopper-v5", "tiny"), dataset_version("confounded/hopper/expert-v1")
    ('confounded/hopper/tiny-v0', 1)
"""

from __future__ import annotations

from confounded_envs.registry import package_registry

__all__ = ["NAMESPACE", "dataset_id", "dataset_version"]

NAMESPACE = "confounded"


def dataset_id(base_id: str, level: str, version: int | None = None) -> str:
    """``("Hopper-v5", "expert")`` -> ``"confounded/hopper/expert-v1"``.

    The name is registry.yaml's; ``version`` defaults to the task's current dataset
    version there (``datasets: version:``) for the levels its recipe names, else 0
    (the tiny data, levels of one's own, a task without a recipe).
    """
    task = package_registry().task(base_id)
    name = task.name if task else base_id.split("-")[0].lower()
    if version is None:
        recipe = task.datasets if task else None
        version = recipe.version if recipe and level in recipe.target_returns else 0
    return f"{NAMESPACE}/{name}/{level}-v{version}"


def dataset_version(dataset_id: str) -> int | None:
    """The ``N`` of an ID's ``-vN`` (``confounded/hopper/expert-v1`` -> 1), or None."""
    tail = dataset_id.rsplit("-v", 1)
    return int(tail[1]) if len(tail) == 2 and tail[1].isdigit() else None
