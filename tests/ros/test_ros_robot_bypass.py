"""The default tree's aerial bypass on the robot backend, every robot node in its own process, over DDS.

Processes: ``m4bt ros executive`` (the mission's default tree, perception remote), ``m4bt ros
drive`` on the Dynamixel emulator (wheels and transform joints on one pty, a peer process),
``m4bt ros flight`` talking UDP to the MAVLink autopilot emulator. This test runs the
autopilot emulator, stands in for FAST-LIO (``/Odometry`` of where the autopilot's point mass
is, through the LiDAR mount), publishes the walled world's costmap and sends the goal.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import NodeProcess
from nav_msgs.msg import OccupancyGrid, Odometry
from ros_system import Observer, ServoLog, world_costmap
from test_ros_executive import BLOCKED_GOAL, MISSION, WORLD, send_goal

from m4bt.executive.mission import load_mission
from m4bt.hardware.mavlink_emulator import MavlinkAutopilotEmulator
from m4bt.ros import topics
from m4bt.ros.conversions import costgrid_to_occupancy_grid
from m4bt.ros.mount import lidar_mount
from m4bt.ros.qos import latched_qos, sensor_qos
from m4bt.ros.runtime import RosRuntime
from m4bt.sim.world import load_world
from m4bt.types import Pose2D

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "hardware"))
from test_mavlink_bridge import fast_config, free_udp_port

WaitFor = Callable[[Callable[[], bool], float, str | Callable[[], str]], None]
StartM4bt = Callable[..., NodeProcess]
StartPeer = Callable[..., subprocess.Popen[bytes]]
START_TIMEOUT_S = 40.0
LIO_PERIOD_S = 0.1


@pytest.mark.timeout(200)
def test_the_default_trees_bypass_transforms_flies_lands_and_transforms_back_on_the_robot(
    start_m4bt: StartM4bt, start_peer: StartPeer, wait_for: WaitFor, tmp_path: Path
) -> None:
    config = load_mission(MISSION).config
    world = load_world(WORLD, config)
    start = world.start
    port = free_udp_port()
    flight = fast_config(port).flight
    link = str(tmp_path / "dxl")
    servos = ServoLog(tmp_path / "servos.log")
    start_peer("emulate-servos", "--link", link, "--log", str(servos.path), "--timeout-s", "190")
    wait_for(lambda: Path(link).exists(), START_TIMEOUT_S, "the emulator's pty")
    drive = start_m4bt(
        *("ros", "drive", "--port", link, "--ros-args", "-p", "morphology.profile_velocity_rpm:=30.0")
    )
    flight_node = start_m4bt(
        *("ros", "flight", "--connection", flight.connection, "--ros-args"),
        *("-p", f"flight.clearance_m:={flight.clearance_m}", "-p", "flight.arrival_tolerance_m:=0.05"),
        *("-p", f"flight.local_origin_x_m:={start.x}", "-p", f"flight.local_origin_y_m:={start.y}"),
    )
    executive = start_m4bt(
        "ros", "executive", "--mission", str(MISSION), "--wait-for-goal", "--out", str(tmp_path / "events")
    )
    processes = {"drive": drive, "flight": flight_node, "executive": executive}

    def outputs() -> str:
        return "\n".join(f"--- {name}\n{node.output()[-3000:]}" for name, node in processes.items())

    mount = lidar_mount(config)
    with (
        MavlinkAutopilotEmulator(port, fast_config(port)) as autopilot,
        RosRuntime("test_robot_bypass") as ros,
    ):
        lio = ros.node.create_publisher(Odometry, topics.LIO_ODOMETRY, sensor_qos(config.ros))

        def publish_lio() -> None:
            """FAST-LIO's pose: the start, moved by the autopilot's local NED position (map y is north)."""
            state = autopilot.state()
            base = Pose2D(start.x + state.east_m, start.y + state.north_m, start.yaw)
            sensor = mount.sensor_pose(base, -state.down_m)
            msg = Odometry()
            msg.header.frame_id, msg.child_frame_id = "camera_init", "body"
            msg.header.stamp = ros.node.get_clock().now().to_msg()
            position, orientation = msg.pose.pose.position, msg.pose.pose.orientation
            position.x, position.y, position.z = sensor.position
            orientation.x, orientation.y, orientation.z, orientation.w = sensor.orientation
            lio.publish(msg)

        ros.node.create_timer(LIO_PERIOD_S, publish_lio)
        observer = Observer(ros, config)
        costmap = ros.node.create_publisher(OccupancyGrid, topics.COSTMAP, latched_qos())
        costmap.publish(
            costgrid_to_occupancy_grid(
                world_costmap(world, config), "map", ros.node.get_clock().now().to_msg()
            )
        )
        wait_for(observer.executive_has_costmap, START_TIMEOUT_S, lambda: f"the costmap\n{outputs()}")
        started_s = time.monotonic()
        send_goal(ros, observer, BLOCKED_GOAL, 1, wait_for)
        wait_for(
            lambda: any(mode["mode"] == "aerial" for mode in observer.modes),
            60.0,
            lambda: f"the joints in aerial mode ({observer.modes})\n{outputs()}",
        )
        wait_for(lambda: autopilot.state().in_air, 30.0, lambda: f"the take-off\n{outputs()}")
        wait_for(lambda: observer.result_of(1) is not None, 90.0, lambda: f"the mission's end\n{outputs()}")
        result = observer.result_of(1)
        assert result is not None and result["outcome"] == "SUCCEEDED", (result, observer.modes, outputs())
        assert next(mode for mode in observer.modes if mode["decision"] == "aerial")["reason"] == "NO_PATH"
        assert observer.modes[-1]["mode"] == "ground", observer.modes
        state = autopilot.state()
        assert not state.in_air and not state.armed
        landed = observer.pose()
        assert landed is not None and landed.distance_to(*BLOCKED_GOAL) <= config.controller.goal_tolerance_m
        assert time.monotonic() - started_s < 120.0
        assert servos.speeds(config.drive.motor_ids) == (0, 0, 0, 0)
        # The mission's flight energy is the battery's (BATTERY_STATUS, hJ at 2 Hz), not the model's.
        measured = result["energy_j"]["aerial"]
        assert measured > 0.0 and result["energy_source"]["aerial"] == "measured (BATTERY_STATUS)"
        assert measured == pytest.approx(state.energy_used_j, abs=config.energy.flight_power_w * 0.6)
