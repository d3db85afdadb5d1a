"""``m4bt replay RUN_FOLDER --ros``: a recorded simulated run published over real DDS, received
by a subscriber here with the ROS message types."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from conftest import REPO_ROOT, NodeProcess
from nav_msgs.msg import OccupancyGrid, Odometry
from std_msgs.msg import String

from m4bt.config import M4Config
from m4bt.observe.replay import read_run
from m4bt.ros.qos import latched_qos, state_qos
from m4bt.ros.runtime import RosRuntime
from m4bt.run import cli_main

WaitFor = Callable[[Callable[[], bool], float, str | Callable[[], str]], None]

SHORT_RUN = """\
tree: {tree}
world:
  size_m: [6.0, 3.0]
  start: {{x: 1.0, y: 1.5}}
  features:
    - {{type: wall, x0: 0.05, y0: 0.05, x1: 5.95, y1: 0.05}}
goals:
  - [4.5, 1.5]
time_limit_s: 3
backend: sim
"""


def test_replay_publishes_the_recorded_topics(
    tmp_path: Path, start_m4bt: Callable[..., NodeProcess], wait_for: WaitFor
) -> None:
    mission = tmp_path / "short.yaml"
    mission.write_text(SHORT_RUN.format(tree=REPO_ROOT / "trees" / "default.yaml"))
    folder = tmp_path / "run"
    assert cli_main([str(mission), "--out", str(folder), "--quiet"]) == 1  # CANCELED at its 3 s limit
    recorded = read_run(folder)
    odometry_count = sum(m.topic == "/odom" for m in recorded.messages)
    config = M4Config().ros
    odometry: list[Odometry] = []
    grids: list[OccupancyGrid] = []
    trees: list[str] = []
    with RosRuntime("test_replay_listener") as ros:
        ros.node.create_subscription(Odometry, "/odom", odometry.append, state_qos(config))
        ros.node.create_subscription(OccupancyGrid, "/m4bt/costmap", grids.append, latched_qos())
        ros.node.create_subscription(String, "/m4bt/tree", lambda m: trees.append(m.data), state_qos(config))
        replay = start_m4bt("replay", "--ros", str(folder), "--rate", "4", "--wait-subscriber-s", "20")
        wait_for(
            lambda: replay.process.poll() is not None, 45.0, lambda: f"the replay's end\n{replay.output()}"
        )
    assert replay.process.returncode == 0, replay.output()
    assert "published" in replay.output()
    assert len(odometry) >= 0.9 * odometry_count, (len(odometry), odometry_count)
    assert odometry[-1].header.frame_id == "map"
    assert grids and len(grids[-1].data) == grids[-1].info.width * grids[-1].info.height
    lines = [json.loads(tree) for tree in trees]
    assert lines[-1]["halted"] and lines[-2]["status"]["/Mission"] == "RUNNING"
