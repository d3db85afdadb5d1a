"""Preemption in the air, on real DDS: a new goal during a flight ends the flying run CANCELED, the
robot lands and folds back to ground, and only then the next run starts (and succeeds)."""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from conftest import NodeProcess
from nav_msgs.msg import OccupancyGrid
from ros_system import Observer, world_costmap
from std_msgs.msg import String
from test_ros_executive import BLOCKED_GOAL, MISSION, START_TIMEOUT_S, WORLD, send_goal

from m4bt.executive.mission import load_mission
from m4bt.ros import topics
from m4bt.ros.conversions import costgrid_to_occupancy_grid
from m4bt.ros.qos import latched_qos, state_qos
from m4bt.ros.runtime import RosRuntime
from m4bt.sim.world import load_world

GROUND_GOAL = (3.5, 5.5)
"""Reachable on the ground from the start (outside the pen)."""


@pytest.mark.timeout(280)
def test_a_goal_sent_during_a_flight_lands_folds_back_then_runs_on_the_ground(
    start_m4bt: Callable[..., NodeProcess], wait_for: Callable[..., None], tmp_path: Path
) -> None:
    config = load_mission(MISSION).config
    world = load_world(WORLD, config)
    sim = start_m4bt("ros", "sim", "--world", str(WORLD))
    executive = start_m4bt("ros", "executive", "--mission", str(MISSION), "--wait-for-goal")

    def outputs() -> str:
        return "\n".join(
            f"--- {name}\n{node.output()[-3000:]}" for name, node in (("sim", sim), ("exe", executive))
        )

    statuses: list[dict[str, Any]] = []
    lock = threading.Lock()

    def on_status(msg: String) -> None:
        with lock:
            statuses.append(json.loads(msg.data))

    with RosRuntime("test_preemption_observer") as ros:
        observer = Observer(ros, config)
        ros.node.create_subscription(String, topics.SIM_STATUS, on_status, state_qos(config.ros))
        costmap = ros.node.create_publisher(OccupancyGrid, topics.COSTMAP, latched_qos())
        costmap.publish(
            costgrid_to_occupancy_grid(
                world_costmap(world, config), "map", ros.node.get_clock().now().to_msg()
            )
        )
        wait_for(observer.matched, START_TIMEOUT_S, lambda: f"the executive's and sim's topics\n{outputs()}")
        wait_for(observer.executive_has_costmap, START_TIMEOUT_S, "the costmap in the executive")

        # 1. A goal in the pen: no ground path, so the robot transforms and takes off.
        send_goal(ros, observer, BLOCKED_GOAL, 1, wait_for)
        wait_for(
            lambda: any(mode["mode"] == "aerial" for mode in observer.modes),
            60.0,
            lambda: f"the robot in aerial mode ({observer.modes})\n{outputs()}",
        )
        # 2. A new goal while it is in the air.
        send_goal(ros, observer, GROUND_GOAL, 2, wait_for)
        wait_for(
            lambda: observer.result_of(2) is not None, 150.0, lambda: f"the second run's end\n{outputs()}"
        )
        first, second = observer.result_of(1), observer.result_of(2)
        assert first is not None and (first["outcome"], first["preempted"]) == ("CANCELED", True), first
        assert second is not None and second["outcome"] == "SUCCEEDED", (second, outputs())
        end = observer.pose()
        assert end is not None and end.distance_to(*GROUND_GOAL) <= config.controller.goal_tolerance_m + 0.05
        # The robot was back on the ground before the second run: nothing it asked was refused.
        with lock:
            refused = statuses[-1]["sim"]["refused"] if statuses else None
        assert refused is not None and refused.get("transform_while_busy", 0) == 0, refused
        assert refused.get("flight_while_busy", 0) == 0, refused
        assert refused.get("velocity_outside_ground_mode", 0) < 5, refused
        last_mode = observer.modes[-1]
        assert (last_mode["mode"], last_mode["decision"]) == ("ground", "ground"), observer.modes
