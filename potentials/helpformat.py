"""The ``--help`` layout of the potentials CLIs: defaults shown where they mean something.

argparse's ``ArgumentDefaultsHelpFormatter`` also prints ``(default: None)`` for flags
whose default depends on other flags or that are required, and ``(default: False)``
for on/off switches; this one leaves those out.
"""

from __future__ import annotations

import argparse

__all__ = ["DefaultsHelpFormatter"]


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Show ``(default: X)`` unless the flag is required or X is None or False."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.required or action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)
