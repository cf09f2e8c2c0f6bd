"""Deprecated: SB3 SAC with split learning rates moved to
:mod:`confounded_envs.benchmark.split_lr_sac`; importable from here for one release,
with a :class:`DeprecationWarning` (saved models that name this module still load)."""

from __future__ import annotations

import warnings

from confounded_envs.benchmark.split_lr_sac import SplitLRSAC, make_sac, without_log_folder

__all__ = ["SplitLRSAC", "make_sac", "without_log_folder"]

warnings.warn(
    "confounded_envs.benchmark.sac is deprecated; import from "
    "confounded_envs.benchmark.split_lr_sac",
    DeprecationWarning,
    stacklevel=2,
)
