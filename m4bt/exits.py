"""Exit statuses of every ``m4bt`` command, and which errors are the user's input, not a bug.

``0`` success, ``1`` the mission (or check) failed, ``2`` bad input (a file, a value, a weights
file), ``3`` an internal error (a bug: the traceback is printed so that it can be reported).
Bad input never prints a traceback.
"""

from __future__ import annotations

import sys

EXIT_SUCCEEDED = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERNAL_ERROR = 3
EXIT_INTERRUPTED = 130
"""The shell's status for a command ended by Ctrl-C (128 + SIGINT)."""


def bad_input_errors() -> tuple[type[BaseException], ...]:
    """The exception types that mean bad input: files, configuration values, weights.

    The weights error is included only when its module is loaded (it imports torch), which is
    the only case in which it can have been raised.
    """
    from m4bt.config import ConfigError
    from m4bt.tree.errors import TreeLoadError

    kinds: list[type[BaseException]] = [ConfigError, TreeLoadError]
    traversability = sys.modules.get("m4bt.perception.traversability")
    if traversability is not None:
        kinds.append(traversability.WeightsError)
    return tuple(kinds)
