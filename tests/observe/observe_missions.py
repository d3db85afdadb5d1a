"""A short simulated mission for the tests of m4bt.observe: a corridor that the robot flies along.

The mission takes the thesis's mode decision (``modes.terrain_energy_weight: null``: the planner's
objective against flight), under which the unseen corridor (cost 50) is dearer than the hop, so
the run holds a transform, a flight and a landing for the logs and monitors to show.
"""

from __future__ import annotations

from pathlib import Path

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
  modes: {{terrain_energy_weight: null}}
time_limit_s: {limit}
backend: sim
"""


def corridor_mission(folder: Path, limit_s: float = 60.0) -> Path:
    """Write the corridor mission into ``folder``; returns its path."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "corridor.yaml"
    path.write_text(CORRIDOR.format(tree=ROOT / "trees" / "default.yaml", limit=limit_s))
    return path
