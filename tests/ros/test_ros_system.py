"""The whole system over ROS on one machine: ``m4bt ros sim``, ``perception`` and ``executive``.

Each node runs in its own process on real DDS; this test sends goals on ``/goal_pose`` as
RViz would and watches the topics. (The drive node on the emulator, and the stop when the
executive dies, are in ``test_ros_executive.py``, which runs the same executive on a costmap
that it publishes itself.)
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import NodeProcess
from nav_msgs.msg import OccupancyGrid
from ros_system import Observer
from test_ros_executive import send_goal

from m4bt.clock import ManualClock
from m4bt.executive.mission import load_mission
from m4bt.planning.controller import LocalController
from m4bt.ros import topics
from m4bt.ros.conversions import occupancy_grid_to_costgrid
from m4bt.ros.drops import DropCounter
from m4bt.ros.qos import latched_qos
from m4bt.ros.runtime import RosRuntime
from m4bt.types import CostGrid

WaitFor = Callable[[Callable[[], bool], float, str | Callable[[], str]], None]
StartM4bt = Callable[..., NodeProcess]
MISSIONS = Path(__file__).resolve().parent / "missions"
WORLD = MISSIONS / "system_world.yaml"
MISSION = MISSIONS / "ros_executive.yaml"
START_TIMEOUT_S = 90.0
RATE_WINDOW_S = 4.0
GOAL = (3.8, 5.0)
BLOCKED_GOAL = (5.2, 5.0)
"""On top of the world's 0.3 m box: no ground path climbs its edge, but a flight lands there."""
SWITCH_REASONS = {"NO_PATH", "IMPASSABLE", "AERIAL_CHEAPER", "RETRY_LOOP", "STUCK", "CONTROLLER_ABORTED"}


@pytest.mark.timeout(300)
def test_the_system_reaches_a_goal_over_ros_and_flies_to_a_goal_on_a_box(
    start_m4bt: StartM4bt, wait_for: WaitFor, tmp_path: Path
) -> None:
    mission = load_mission(MISSION)
    config = mission.config
    drops = DropCounter("test", ManualClock(), config.ros.drop_warning_period_s)
    processes = {
        "sim": start_m4bt("ros", "sim", "--world", str(WORLD)),
        "perception": start_m4bt("ros", "perception", "--mission", str(MISSION)),
        "executive": start_m4bt("ros", "executive", "--mission", str(MISSION), "--wait-for-goal"),
    }
    costmaps: list[tuple[float, Any]] = []

    def outputs() -> str:
        return "\n".join(f"--- {name}\n{node.output()[-2500:]}" for name, node in processes.items())

    def latest_grid() -> CostGrid | None:
        return occupancy_grid_to_costgrid(costmaps[-1][1], drops) if costmaps else None

    with RosRuntime("test_system") as ros:
        observer = Observer(ros, config)
        ros.node.create_subscription(
            OccupancyGrid, topics.COSTMAP, lambda msg: costmaps.append((time.monotonic(), msg)), latched_qos()
        )
        wait_for(observer.matched, START_TIMEOUT_S, lambda: f"the nodes' publishers\n{outputs()}")

        # The perception node's costmap: 2 Hz, the world grid's metadata, the start area mapped.
        def mapped() -> bool:
            grid = latest_grid()
            if grid is None:
                return False
            row, col = grid.world_to_cell(2.0, 5.0)
            return bool(np.count_nonzero(grid.data[row - 10 : row + 11, col - 10 : col + 11] >= 0) > 100)

        wait_for(mapped, START_TIMEOUT_S, lambda: f"the start area mapped\n{outputs()}")
        window_start = time.monotonic()
        time.sleep(RATE_WINDOW_S)
        arrivals = [t for t, _ in costmaps if t >= window_start]
        rate_hz = (len(arrivals) - 1) / (arrivals[-1] - arrivals[0])
        assert abs(rate_hz - config.costmap.publish_rate_hz) <= 0.5, arrivals
        grid = latest_grid()
        assert grid is not None and grid.shape == (1000, 1000) and grid.resolution_m == 0.1
        assert (grid.origin_x_m, grid.origin_y_m) == (-50.0, -50.0)

        # A goal on the mapped floor: reached on the ground, along the published path.
        start = observer.pose()
        assert start is not None
        send_goal(ros, observer, GOAL, 1, wait_for)
        wait_for(lambda: observer.result_of(1) is not None, 90.0, lambda: f"the mission's end\n{outputs()}")
        result = observer.result_of(1)
        assert result is not None and result["outcome"] == "SUCCEEDED", (result, observer.modes, outputs())
        end = observer.pose()
        assert end is not None and end.distance_to(*GOAL) <= config.controller.goal_tolerance_m + 0.05
        path = observer.paths[0]
        assert math.dist(path[0], (start.x, start.y)) < 0.3 and math.dist(path[-1], GOAL) < 0.1
        limit = LocalController(config.controller, config.drive, config.planner).max_speed_mps
        commands = np.array(observer.cmd_vels)
        assert len(commands) > 10 and np.all(np.abs(commands[:, 0]) <= limit + 1e-6)
        assert np.all(np.abs(commands[:, 1]) <= config.controller.max_yaw_rate_rad_s + 1e-6)

        # A goal on the box: the tree decides to fly, and the robot is (or gets) in aerial mode.
        # (The first goal may have been reached by air: the default tree ends a mission as soon
        # as the robot lands within tolerance, before it folds back to ground mode.)
        with observer.lock:
            before = len(observer.modes)
        send_goal(ros, observer, BLOCKED_GOAL, 2, wait_for)

        def modes_since() -> list[dict[str, Any]]:
            with observer.lock:
                return observer.modes[before:]

        wait_for(
            lambda: any(mode["decision"] == "aerial" for mode in modes_since()),
            60.0,
            lambda: f"the aerial decision on /m4bt/mode ({observer.modes})\n{outputs()}",
        )
        switch = next(mode for mode in modes_since() if mode["decision"] == "aerial")
        assert switch["reason"] in SWITCH_REASONS, observer.modes
        wait_for(
            lambda: observer.modes[-1]["mode"] == "aerial",
            30.0,
            lambda: f"the robot in aerial mode ({observer.modes})\n{outputs()}",
        )
        assert all(node.process.poll() is None for node in processes.values()), outputs()
