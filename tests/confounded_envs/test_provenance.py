"""Provenance: the library versions and source revision that files record."""

from __future__ import annotations

import re
from importlib.metadata import version

import numpy as np

from confounded_envs import load_checkpoint
from confounded_envs.provenance import library_versions, requirements, source_revision
from confounded_envs.registry import package_registry


def test_library_versions_are_the_installed_ones_and_skip_missing_packages():
    got = library_versions(("numpy", "gymnasium", "no-such-distribution-xyz"))
    assert got == {"numpy": version("numpy"), "gymnasium": version("gymnasium")}
    assert got["numpy"] == np.__version__


def test_requirements_pin_each_library():
    assert requirements(("numpy",)) == [f"numpy=={np.__version__}"]


def test_source_revision_is_a_commit_in_a_git_tree():
    rev = source_revision()
    assert rev is None or re.fullmatch(r"[0-9a-f]{40}(-dirty)?", rev)


def test_packaged_checkpoints_predate_the_record_and_load_with_none():
    # Hash-protected records: they get versions when they are refitted.
    entry = next(iter(package_registry().checkpoints.values()))
    assert load_checkpoint(entry.path).metadata.versions == {}
