"""A short simulated mission (a corridor; the robot flies past its wall), run once per module."""

from __future__ import annotations

from pathlib import Path

import pytest

from m4bt.executive import cli_main

ROOT = Path(__file__).parents[2]

CORRIDOR = """\
tree: {tree}
world:
  size_m: [6.0, 3.0]
  start: {{x: 1.0, y: 1.5}}
  features:
    - {{type: wall, x0: 0.05, y0: 0.05, x1: 5.95, y1: 0.05}}
goals:
  - [4.5, 1.5]
config:
  executive: {{tick_rate_hz: 20.0}}
time_limit_s: {limit}
backend: sim
"""


def corridor_mission(folder: Path, limit_s: float = 60.0) -> Path:
    """Write the corridor mission into ``folder``; returns its path."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "corridor.yaml"
    path.write_text(CORRIDOR.format(tree=ROOT / "trees" / "default.yaml", limit=limit_s))
    return path


@pytest.fixture(scope="session")
def run_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The run folder of ``m4bt run`` on the corridor mission (it succeeds)."""
    folder = tmp_path_factory.mktemp("run")
    mission = corridor_mission(folder / "mission")
    assert cli_main([str(mission), "--out", str(folder / "out"), "--quiet"]) == 0
    return folder / "out"
