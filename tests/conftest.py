"""Marks of the whole suite, and its watchdog.

``slow`` goes on the modules that run whole missions, nodes or training: ``pytest -m "not slow and
not ros"`` is the fast subset (README); the full suite stays the test command. A test elsewhere
that takes more than about 10 s carries ``@pytest.mark.slow`` itself.

pytest-timeout (``timeout`` in pyproject.toml) fails a test that runs too long by a signal, which
Python handles only between bytecodes: a test stuck inside C (a ZMQ context's ``term``, a DDS
call) would hang the whole run. The watchdog below dumps every thread's stack and ends the run
when a test's setup, call and teardown outlive three such timeouts by :data:`WATCHDOG_GRACE_S`.
"""

from __future__ import annotations

import faulthandler
import os
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

import pytest

TESTS = Path(__file__).resolve().parent
SLOW_MODULES = (
    "sim/test_missions.py",  # whole simulated missions
    "perception/test_training.py",  # trains the CNN
    "ros",  # real DDS, nodes in other processes
)
"""Test modules (or folders), relative to tests/, whose tests are all slow."""


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    slow = [TESTS / module for module in SLOW_MODULES]
    for item in items:
        path = Path(str(item.fspath))
        if any(path == place or place in path.parents for place in slow):
            item.add_marker(pytest.mark.slow)


WATCHDOG_GRACE_S = 60.0
"""How long a test may run past pytest-timeout's limits before the watchdog ends the run (s)."""
_watchdog_stream: TextIO | None = None


def pytest_configure(config: pytest.Config) -> None:
    """Keep a copy of the terminal's stderr: pytest captures fd 2 while a test runs."""
    global _watchdog_stream
    _watchdog_stream = os.fdopen(os.dup(2), "w")


def pytest_unconfigure(config: pytest.Config) -> None:
    if _watchdog_stream is not None:
        _watchdog_stream.close()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item) -> Iterator[None]:
    """Arm the watchdog for the test's setup, call and teardown (each has the timeout)."""
    marker = item.get_closest_marker("timeout")
    limit_s = float(marker.args[0] if marker and marker.args else item.config.getini("timeout") or 0)
    if limit_s > 0 and _watchdog_stream is not None:
        faulthandler.dump_traceback_later(3 * limit_s + WATCHDOG_GRACE_S, exit=True, file=_watchdog_stream)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()
