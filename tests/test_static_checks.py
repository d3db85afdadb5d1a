"""ruff and mypy run as part of the test suite, so that `.ci/run` (pytest) runs them too.

They run from this interpreter's environment (``sys.executable -m ...``), on the paths the
README names; a failure shows their output.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def run_tool(*arguments: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", *arguments], cwd=ROOT, capture_output=True, text=True, timeout=280, check=False
    )


def test_ruff_check_is_clean() -> None:
    result = run_tool("ruff", "check", "m4bt", "benchmarks", "tests")
    assert result.returncode == 0, f"ruff check m4bt benchmarks tests:\n{result.stdout}{result.stderr}"


@pytest.mark.slow
def test_mypy_is_clean() -> None:
    result = run_tool("mypy", "m4bt", "benchmarks")
    assert result.returncode == 0, f"mypy m4bt benchmarks:\n{result.stdout}{result.stderr}"
