"""The ``ros`` backend as the executive's registry knows it: its name and the check of its choices.

Imports no rclpy: a mission on this backend can be checked (``m4bt validate``) without ROS.
"""

from __future__ import annotations

from m4bt.config import M4Config
from m4bt.executive.backends import BackendSpec
from m4bt.executive.mission import Mission
from m4bt.tree import Location, TreeError
from m4bt.tree.yaml_source import display_path

PERCEPTION_SOURCES = ("remote", "in_process")
CONTROLLERS = ("builtin", "nav2")


def config_problems(config: M4Config) -> list[str]:
    """What is wrong with the backend's own choices in ``config.ros`` (empty when nothing)."""
    problems = []
    for name, value, choices in (
        ("executive_perception", config.ros.executive_perception, PERCEPTION_SOURCES),
        ("executive_controller", config.ros.executive_controller, CONTROLLERS),
    ):
        if value not in choices:
            problems.append(f"'ros.{name}': expected one of {', '.join(choices)}, found {value!r}")
    return problems


def check_mission(mission: Mission) -> list[TreeError]:
    """The problems of :func:`config_problems`, at the mission file."""
    where = Location(display_path(mission.file))
    return [TreeError.at(where, f"config: {problem}") for problem in config_problems(mission.config)]


BACKEND = BackendSpec(
    name="ros",
    factory="m4bt.ros.backend:create_backend",
    check="m4bt.ros.spec:check_mission",
)
