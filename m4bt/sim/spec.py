"""The ``sim`` backend as the executive's registry knows it: its name, its ``world:`` key and its check.

Light on purpose (numpy and torch load only when a mission is checked or run on it).
"""

from __future__ import annotations

from m4bt.executive.backends import BackendSpec
from m4bt.executive.mission import Mission
from m4bt.tree import TreeError


def check_mission(mission: Mission) -> list[TreeError]:
    """Every problem of the mission's ``world:`` and of its goals in that world (file:line:col)."""
    from m4bt.sim.world import mission_world_errors  # numpy and scipy: only for missions with a world

    return mission_world_errors(mission.file, mission.goals, mission.config)


BACKEND = BackendSpec(
    name="sim",
    factory="m4bt.sim.backend:create_backend",
    mission_keys={"world": "the simulated world: size, features, start; see docs/simulator.md"},
    check="m4bt.sim.spec:check_mission",
)
