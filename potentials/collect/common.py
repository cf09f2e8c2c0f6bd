"""Deprecated: ``potentials.collect.common`` was split by what it held (importable from
here for one release, with a :class:`DeprecationWarning`):

- ``log`` -> :mod:`potentials.collect.progress`;
- ``returns`` -> :mod:`potentials.collect.record`;
- ``AUTHOR``, ``command`` -> :mod:`potentials.collect.write`;
- ``atomic_json`` -> :mod:`potentials.atomic`.
"""

from __future__ import annotations

import warnings

from potentials.atomic import atomic_json
from potentials.collect.progress import log
from potentials.collect.record import returns
from potentials.collect.write import AUTHOR, command

__all__ = ["AUTHOR", "atomic_json", "command", "log", "returns"]

warnings.warn(
    "potentials.collect.common is deprecated: log is in potentials.collect.progress, "
    "returns in potentials.collect.record, AUTHOR and command in potentials.collect.write, "
    "atomic_json in potentials.atomic",
    DeprecationWarning,
    stacklevel=2,
)
