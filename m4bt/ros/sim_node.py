"""``m4bt ros sim``: the simulated M4 as a ROS 2 robot, in real time.

Runs :class:`~m4bt.sim.robot.SimRobot` in a world (the ``world:`` of a mission file, or a world
file) and stands in for the robot's own ROS nodes:

* FAST-LIO: ``/cloud_registered_body`` (``sensor_msgs/PointCloud2``, the scan in the LiDAR's
  frame ``body``) and ``/Odometry`` (``nav_msgs/Odometry``, the LiDAR's pose in
  ``camera_init``), both through the LiDAR mount (:mod:`m4bt.ros.mount`), so that a consumer
  undoes the mount as it does on the robot;
* the drive: ``/odom`` (wheel odometry, ``odom`` -> ``base_link``) from the simulated encoders,
  and ``/cmd_vel`` in;
* the transform joints and the flight: the requests of :mod:`m4bt.ros.robot_commands`.

The simulation steps on a ROS timer at the drive rate, by the wall time elapsed, so simulated
time keeps pace with ROS time (stamps are ROS time at the simulated instant). Every callback
runs in one SingleThreadedExecutor thread: SimRobot is not thread-safe.
``/m4bt/sim/status`` carries the ground truth and the simulator's counters (JSON, 1 Hz).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
import threading
from pathlib import Path
from typing import Any

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String

from m4bt.clock import ManualClock, WallClock
from m4bt.config import M4Config
from m4bt.ros import topics
from m4bt.ros.clock import RosClock
from m4bt.ros.conversions import (
    Odometry2D,
    odometry_from_2d,
    seconds_to_stamp,
    twist_to_twist2d,
    xyz_to_pointcloud2,
)
from m4bt.ros.drops import DropCounter
from m4bt.ros.mount import LidarMount, lidar_mount
from m4bt.ros.node_main import EXIT_BAD_CONFIG, add_node_arguments, run_node, split_ros_arguments
from m4bt.ros.qos import command_qos, fast_lio_qos, state_qos
from m4bt.ros.robot_commands import RobotCommandServer
from m4bt.ros.runtime import RosRuntime
from m4bt.sim.robot import SimRobot
from m4bt.sim.world import World, load_world
from m4bt.tree import TreeLoadError

log = logging.getLogger(__name__)

LIO_FRAME = "camera_init"
"""FAST-LIO's world frame: the LiDAR's frame at start-up."""
SENSOR_FRAME = "body"
"""FAST-LIO's body frame: the LiDAR's (IMU's) frame."""
CONFIG_SECTIONS = ("sim", "robot", "drive", "energy", "estimation", "morphology", "ros")
"""Configuration sections that the sim node declares as ROS parameters."""


class SimNode:
    """Steps ``robot`` in real time; carries its sensors and commands over ROS (see the module docstring)."""

    def __init__(
        self, node: Node, robot: SimRobot, clock: ManualClock, config: M4Config, mount: LidarMount
    ) -> None:
        self._node = node
        self._robot = robot
        self._sim_clock = clock
        self._config = config
        self._mount = mount
        self._wall = WallClock()
        self._last_wall_s = self._wall.now()
        self._ros_clock = node.get_clock()
        # ROS time of simulated time 0: stamps follow ROS time while the simulation keeps pace.
        self._ros_offset_s = self._ros_clock.now().nanoseconds * 1e-9 - clock.now()
        self.drops = DropCounter(
            f"{node.get_name()} {topics.CMD_VEL}", RosClock(self._ros_clock), config.ros.drop_warning_period_s
        )
        self._cloud_publisher = node.create_publisher(PointCloud2, topics.CLOUD, fast_lio_qos(config.ros))
        self._lio_publisher = node.create_publisher(Odometry, topics.LIO_ODOMETRY, fast_lio_qos(config.ros))
        self._odom_publisher = node.create_publisher(Odometry, topics.ODOM, state_qos(config.ros))
        self._status_publisher = node.create_publisher(String, topics.SIM_STATUS, state_qos(config.ros))
        self._commands = RobotCommandServer(node, config.ros, robot)
        node.create_subscription(Twist, topics.CMD_VEL, self._on_cmd_vel, command_qos(config.ros))
        self._last_lio_s: float | None = None
        self._last_wheel_s: float | None = None
        self.scans_published = 0
        self.steps = 0
        self.late_steps = 0
        node.create_timer(1.0 / config.drive.loop_rate_hz, self.step)
        node.create_timer(config.ros.health_period_s, self.publish_status)

    def _stamp(self, sim_s: float) -> Any:
        return seconds_to_stamp(sim_s + self._ros_offset_s)

    def _on_cmd_vel(self, msg: Twist) -> None:
        twist = twist_to_twist2d(msg, self.drops)
        if twist is not None:
            self._robot.send_velocity(twist)

    def step(self) -> None:
        """Simulate the wall time since the last step, then publish what the sensors produced."""
        now_s = self._wall.now()
        dt_s = now_s - self._last_wall_s
        self._last_wall_s = now_s
        if dt_s > 2.0 / self._config.drive.loop_rate_hz:
            self.late_steps += 1
        self._robot.step(dt_s)
        self.steps += 1
        self._commands.poll()
        self._publish_wheels()
        self._publish_lio()
        scan = self._robot.body_point_cloud()
        if scan is not None:
            frame, _ = scan
            points = self._mount.points_to_sensor(frame.points)
            self._cloud_publisher.publish(
                xyz_to_pointcloud2(points, SENSOR_FRAME, self._stamp(frame.stamp_s))
            )
            self.scans_published += 1

    def _publish_wheels(self) -> None:
        odometry = self._robot.wheel_odometry()
        if odometry is None or odometry.stamp_s == self._last_wheel_s:
            return
        self._last_wheel_s = odometry.stamp_s
        ros = self._config.ros
        msg = odometry_from_2d(
            Odometry2D(
                pose=odometry.pose,
                twist=odometry.twist,
                stamp_s=odometry.stamp_s + self._ros_offset_s,
                frame_id=ros.odom_frame,
                child_frame_id=ros.base_frame,
                pose_covariance=odometry.pose_covariance,
                twist_covariance=odometry.twist_covariance,
            )
        )
        self._odom_publisher.publish(msg)

    def _publish_lio(self) -> None:
        lio = self._robot.lio_pose()
        if lio is None or lio.stamp_s == self._last_lio_s:
            return
        self._last_lio_s = lio.stamp_s
        attitude = self._robot.truth_attitude()
        sensor = self._mount.sensor_pose(lio.pose, attitude.z_m, attitude.roll_rad, attitude.pitch_rad)
        msg = Odometry()
        msg.header.frame_id = LIO_FRAME
        msg.header.stamp = self._stamp(lio.stamp_s)
        msg.child_frame_id = SENSOR_FRAME
        position, orientation = msg.pose.pose.position, msg.pose.pose.orientation
        position.x, position.y, position.z = sensor.position
        orientation.x, orientation.y, orientation.z, orientation.w = sensor.orientation
        self._lio_publisher.publish(msg)

    def status(self) -> dict[str, Any]:
        """Ground truth, mode, simulator counters and the node's own, as JSON data."""
        truth = self._robot.truth()
        return {
            "stamp_s": self._sim_clock.now() + self._ros_offset_s,
            "truth": {"x": truth.x, "y": truth.y, "yaw": truth.yaw, "z": self._robot.truth_z_m()},
            "mode": self._robot.mode().value,
            "energy_j": self._robot.energy_j(),
            "sim": dataclasses.asdict(self._robot.status()),
            "steps": self.steps,
            "late_steps": self.late_steps,
            "scans_published": self.scans_published,
            "cmd_vel_dropped": self.drops.counts,
        }

    def publish_status(self) -> None:
        self._status_publisher.publish(String(data=json.dumps(self.status())))


def main(argv: list[str]) -> int:
    """``m4bt ros sim``: simulate M4 as a ROS robot until SIGINT or SIGTERM; returns the exit status."""
    own, ros_arguments = split_ros_arguments(argv)
    parser = argparse.ArgumentParser(
        prog="m4bt ros sim",
        description="The simulated M4 as a ROS 2 robot in real time: publishes /cloud_registered_body and "
        "/Odometry (as FAST-LIO) and /odom (as the drive), consumes /cmd_vel, serves transforms and flights.",
    )
    parser.add_argument(
        "--world",
        type=Path,
        default=None,
        help="world file, or a mission file with a world: key (default: the --mission file)",
    )
    add_node_arguments(parser)
    args = parser.parse_args(own)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    world_file = args.world or args.mission
    if world_file is None:
        parser.error("give --world FILE (or a --mission file with a world: key)")

    def serve(ros: RosRuntime, config: M4Config, stop: threading.Event) -> int:
        try:
            world: World = load_world(world_file, config)
        except TreeLoadError as error:
            print(f"m4bt ros sim: {error}", file=sys.stderr)
            return EXIT_BAD_CONFIG
        clock = ManualClock()
        robot = SimRobot(world, clock, config)
        SimNode(ros.node, robot, clock, config, lidar_mount(config))
        start = world.start
        print(
            json.dumps({"event": "started", "world": world.name, "start": [start.x, start.y, start.yaw]}),
            flush=True,
        )
        while not stop.wait(0.5):
            pass
        return 0

    return run_node("m4bt ros sim", "m4bt_sim", args.mission, ros_arguments, CONFIG_SECTIONS, serve)
