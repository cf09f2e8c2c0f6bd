"""Deprecated: ``collect_sac`` (train the behaviour policy, collect its levels) moved to
:mod:`potentials.collect.behaviour_sac`; importable from here for one release, with a
:class:`DeprecationWarning`."""

from __future__ import annotations

import warnings

from potentials.collect.behaviour_sac import collect_sac

__all__ = ["collect_sac"]

warnings.warn(
    "potentials.collect.sac is deprecated; import from potentials.collect.behaviour_sac "
    "(or potentials.collect)",
    DeprecationWarning,
    stacklevel=2,
)
