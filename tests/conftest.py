"""Marks of the whole suite: ``slow`` on the modules that run whole missions, nodes or training.

``pytest -m "not slow and not ros"`` is the fast subset (README); the full suite stays the test
command. A test elsewhere that takes more than about 10 s carries ``@pytest.mark.slow`` itself.
"""

from __future__ import annotations

from pathlib import Path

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
