"""The executive node driving the simulated robot over real DDS, every node in its own process.

Processes: ``m4bt ros sim`` (the robot, as FAST-LIO and the drive publish it), ``m4bt ros
executive`` (the mission's tree, perception remote), ``m4bt ros drive`` on the Dynamixel
emulator (a second consumer of ``/cmd_vel``, for the stop when the executive dies), and this
test, which publishes the costmap of the simulated world (the walls as a perfect perception
would see them) and sends goals on ``/goal_pose``.
"""

from __future__ import annotations

import math
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import NodeProcess
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid
from ros_system import Observer, ServoLog, world_costmap

from m4bt.config import M4Config
from m4bt.executive.mission import load_mission
from m4bt.planning.controller import LocalController
from m4bt.ros import topics
from m4bt.ros.conversions import costgrid_to_occupancy_grid, pose2d_to_pose_stamped
from m4bt.ros.qos import latched_qos, state_qos
from m4bt.ros.runtime import RosRuntime
from m4bt.sim.world import load_world
from m4bt.types import Pose2D

WaitFor = Callable[[Callable[[], bool], float, str | Callable[[], str]], None]
StartM4bt = Callable[..., NodeProcess]
StartPeer = Callable[..., subprocess.Popen[bytes]]
MISSIONS = Path(__file__).resolve().parent / "missions"
WORLD = MISSIONS / "system_world.yaml"
MISSION = MISSIONS / "ros_executive.yaml"
START_TIMEOUT_S = 40.0
REACHABLE_GOAL = (3.5, 5.5)
BLOCKED_GOAL = (7.5, 7.5)
"""Inside the walled pen: no ground path, but free ground to land on."""
GOAL_IN_THE_PEN = (7.5, 8.3)
"""Reachable by ground from the landing point."""


def send_goal(
    ros: RosRuntime, observer: Observer, goal: tuple[float, float], run: int, wait_for: WaitFor
) -> None:
    """Publish ``goal`` on /goal_pose until the executive has started run number ``run``."""
    publisher = ros.node.create_publisher(PoseStamped, topics.GOAL_POSE, state_qos(M4Config().ros))
    wait_for(lambda: publisher.get_subscription_count() > 0, START_TIMEOUT_S, "the executive's /goal_pose")
    deadline_s = time.monotonic() + START_TIMEOUT_S
    while observer.runs_started() < run:
        assert time.monotonic() < deadline_s, f"the executive did not start run {run}"
        stamp = ros.node.get_clock().now().to_msg()
        publisher.publish(pose2d_to_pose_stamped(Pose2D(goal[0], goal[1], 0.0), "map", stamp))
        time.sleep(1.0)
    # The publisher lives as long as the node. [!] Destroyed here, from the test's thread, it raced
    # the runtime's spin thread, which held its event handler in the wait set: the spin thread died
    # (InvalidHandle) and the observer heard nothing more, the mission's result included.


@pytest.mark.timeout(240)
def test_the_executive_drives_the_simulated_robot_flies_over_a_blocked_goal_and_its_death_stops_the_wheels(
    start_m4bt: StartM4bt, start_peer: StartPeer, wait_for: WaitFor, tmp_path: Path
) -> None:
    mission = load_mission(MISSION)
    config = mission.config
    world = load_world(WORLD, config)
    link = str(tmp_path / "dxl")
    servos = ServoLog(tmp_path / "servos.log")
    start_peer("emulate-servos", "--link", link, "--log", str(servos.path), "--timeout-s", "230")
    wait_for(lambda: Path(link).exists(), START_TIMEOUT_S, "the emulator's pty")
    drive = start_m4bt("ros", "drive", "--port", link, "--no-joints")  # the simulator transforms
    sim = start_m4bt("ros", "sim", "--world", str(WORLD))
    executive = start_m4bt(
        "ros", "executive", "--mission", str(MISSION), "--wait-for-goal", "--out", str(tmp_path / "events")
    )
    processes = {"drive": drive, "sim": sim, "executive": executive}

    def outputs() -> str:
        return "\n".join(f"--- {name}\n{node.output()[-3000:]}" for name, node in processes.items())

    with RosRuntime("test_system_observer") as ros:
        observer = Observer(ros, config)
        costmap = ros.node.create_publisher(OccupancyGrid, topics.COSTMAP, latched_qos())
        costmap.publish(
            costgrid_to_occupancy_grid(
                world_costmap(world, config), "map", ros.node.get_clock().now().to_msg()
            )
        )
        wait_for(
            lambda: observer.pose() is not None,
            START_TIMEOUT_S,
            lambda: f"/Odometry from the sim\n{outputs()}",
        )
        wait_for(
            observer.matched, START_TIMEOUT_S, lambda: f"every publisher the test listens to\n{outputs()}"
        )
        # Unknown ground costs 50: on that map flying is the cheaper way to any goal, so goals
        # are sent once the executive has the world's costmap.
        wait_for(observer.executive_has_costmap, START_TIMEOUT_S, "the costmap in the executive")
        start = observer.pose()
        assert start is not None and start.distance_to(world.start.x, world.start.y) < 0.1

        # 1. A reachable goal: the robot drives there on the path the executive publishes.
        send_goal(ros, observer, REACHABLE_GOAL, 1, wait_for)
        wait_for(
            lambda: observer.result_of(1) is not None, 90.0, lambda: f"the first mission's end\n{outputs()}"
        )
        result = observer.result_of(1)
        assert result is not None and result["outcome"] == "SUCCEEDED", (result, outputs())
        end = observer.pose()
        assert (
            end is not None and end.distance_to(*REACHABLE_GOAL) <= config.controller.goal_tolerance_m + 0.05
        )
        first_path = observer.paths[0]
        assert (
            math.dist(first_path[0], (start.x, start.y)) < 0.3
            and math.dist(first_path[-1], REACHABLE_GOAL) < 0.1
        )
        limit = LocalController(config.controller, config.drive, config.planner).max_speed_mps
        commands = np.array(observer.cmd_vels)
        assert len(commands) > 10, outputs()
        assert np.all(np.abs(commands[:, 0]) <= limit + 1e-6)
        assert np.all(np.abs(commands[:, 1]) <= config.controller.max_yaw_rate_rad_s + 1e-6)

        # 2. A goal inside the pen: no ground path twice, so the tree switches to aerial, the
        # robot transforms, flies in, lands and transforms back.
        send_goal(ros, observer, BLOCKED_GOAL, 2, wait_for)
        wait_for(
            lambda: any(mode["decision"] == "aerial" for mode in observer.modes),
            30.0,
            lambda: f"the aerial decision on /m4bt/mode ({observer.modes})\n{outputs()}",
        )
        switch = next(mode for mode in observer.modes if mode["decision"] == "aerial")
        assert switch["reason"] == "NO_PATH", observer.modes
        wait_for(
            lambda: any(mode["mode"] == "aerial" for mode in observer.modes), 20.0, "the robot in aerial mode"
        )
        wait_for(lambda: observer.result_of(2) is not None, 60.0, lambda: f"the flight's end\n{outputs()}")
        result = observer.result_of(2)
        assert result is not None and result["outcome"] == "SUCCEEDED", (result, observer.modes)
        landed = observer.pose()
        assert (
            landed is not None
            and landed.distance_to(*BLOCKED_GOAL) <= config.controller.goal_tolerance_m + 0.05
        )

        # 3. Kill the executive while it drives: the drive stops the wheels on its own.
        send_goal(ros, observer, GOAL_IN_THE_PEN, 3, wait_for)
        wait_for(
            lambda: any(units not in (0, None) for units in servos.speeds(config.drive.motor_ids)),
            30.0,
            lambda: (
                f"the wheels driving toward the third goal: {observer.cmd_vels[-5:]} {observer.results[-1:]} "
                f"{observer.pose()} {observer.paths[-1:]}\n{outputs()}"
            ),
        )
        killed_s = time.monotonic()
        executive.process.kill()
        wait_for(lambda: servos.speeds(config.drive.motor_ids) == (0, 0, 0, 0), 2.0, "the wheels to stop")
        stopped_after_s = servos.all_stopped_since(config.drive.motor_ids, killed_s) - killed_s
        reaction_s = 1.0 / config.drive.loop_rate_hz
        assert stopped_after_s <= config.drive.command_timeout_s + reaction_s, stopped_after_s
        assert drive.process.poll() is None and sim.process.poll() is None, outputs()
