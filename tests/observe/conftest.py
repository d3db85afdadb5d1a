"""The corridor mission's run folder (``m4bt run``), made once per session."""

from __future__ import annotations

from pathlib import Path

import pytest
from observe_missions import corridor_mission

from m4bt.run import cli_main


@pytest.fixture(scope="session")
def run_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The run folder of ``m4bt run`` on the corridor mission (it succeeds)."""
    folder = tmp_path_factory.mktemp("run")
    mission = corridor_mission(folder / "mission")
    assert cli_main([str(mission), "--out", str(folder / "out"), "--quiet"]) == 0
    return folder / "out"
