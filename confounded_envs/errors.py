"""User errors: one class for a mistake in what was asked, the CLI wrapper that prints it,
and the type tests the input checks share.

Library code raises :class:`UserError` (a ``ValueError``, so ``except ValueError`` in
user code keeps working) when the input, not the code, is wrong: a bad argument, a
damaged file, a missing dataset. The message names the problem and the fix. The
command-line entry points run through :func:`run_cli`, which prints such an error as
one ``error:`` line and exits 2, as argparse does, and leaves every other exception
(a bug) a full traceback.

Example:
    >>> def main() -> int:
    ...     raise UserError("--steps must be > 0, got -5")
    >>> run_cli(main, "prog")  # prints "prog: error: --steps must be > 0, got -5" to stderr
    2
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

__all__ = ["UserError", "EXIT_USER_ERROR", "EXIT_INTERRUPTED", "is_int", "is_number", "run_cli"]

EXIT_USER_ERROR = 2  # argparse's code for a usage error
EXIT_INTERRUPTED = 130  # 128 + SIGINT, what a shell reports for Ctrl-C


class UserError(ValueError):
    """The input is wrong, not the code: the message says what and how to fix it."""


def is_int(v: Any) -> bool:
    """A Python ``int`` (a ``bool`` is not one here: ``True`` is no count)."""
    return isinstance(v, int) and not isinstance(v, bool)


def is_number(v: Any) -> bool:
    """A Python ``int`` or ``float``, not a ``bool`` (finiteness is the caller's check)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def run_cli(main: Callable[[], int | None], prog: str, resumable: bool = True) -> int:
    """Run a CLI body: a :class:`UserError` becomes one line and exit 2, Ctrl-C exit 130.

    Args:
        main: the body; its return value is the exit code (None means 0).
        prog: the command's name, as the user typed it (``python -m potentials.fit``).
        resumable: whether rerunning the same command resumes (said on Ctrl-C).
    """
    try:
        return main() or 0
    except UserError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        hint = "; rerun the same command to resume" if resumable else ""
        print(f"\n{prog}: interrupted{hint}", file=sys.stderr)
        return EXIT_INTERRUPTED
