"""Old public module paths that moved stay importable for one release: each warns with
a DeprecationWarning and gives the very objects of the new home."""

from __future__ import annotations

import importlib
import sys

import pytest


def _import_fresh(name: str):
    """Import ``name`` anew, so its module-level warning fires in this test."""
    sys.modules.pop(name, None)
    parent, _, child = name.rpartition(".")
    if parent in sys.modules and hasattr(sys.modules[parent], child):
        delattr(sys.modules[parent], child)
    return importlib.import_module(name)


# old module -> (new module, the names it re-exports)
SHIMS = {
    "confounded_envs.benchmark.sac": {
        "confounded_envs.benchmark.split_lr_sac": ["SplitLRSAC", "make_sac", "without_log_folder"]
    },
    "potentials.collect.sac": {"potentials.collect.behaviour_sac": ["collect_sac"]},
    "potentials.collect.common": {
        "potentials.collect.progress": ["log"],
        "potentials.collect.record": ["returns"],
        "potentials.collect.write": ["AUTHOR", "command"],
        "potentials.atomic": ["atomic_json"],
    },
}


@pytest.mark.parametrize("old", sorted(SHIMS))
def test_an_old_module_warns_and_re_exports_the_same_objects(old):
    with pytest.warns(DeprecationWarning, match=old.replace(".", r"\.")):
        shim = _import_fresh(old)
    names = []
    for new, moved in SHIMS[old].items():
        home = importlib.import_module(new)
        for name in moved:
            assert getattr(shim, name) is getattr(home, name), (old, name)
        names += moved
    assert sorted(shim.__all__) == sorted(names)


def test_diskfull_replaced_via_moved_to_atomic():
    import potentials.diskfull as diskfull
    from potentials.atomic import replaced_via

    with pytest.warns(DeprecationWarning, match="potentials.atomic.replaced_via"):
        from potentials.diskfull import replaced_via as old
    assert old is replaced_via
    assert "replaced_via" not in diskfull.__all__  # diskfull holds the disk-full handling
    with pytest.raises(AttributeError, match="no_such_name"):
        diskfull.no_such_name  # noqa: B018
