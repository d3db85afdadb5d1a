"""``m4bt ros drive``: the ground drive as a ROS 2 node (the thesis's ``dyn4wd_gs``).

Subscribes ``/cmd_vel`` (``geometry_msgs/Twist``) and hands each command to
:class:`~m4bt.hardware.drive.GroundDrive`, which drives the four Dynamixel wheel servos at
50 Hz and stops them 300 ms after the last command (``drive.command_timeout_s``). Publishes
the wheel odometry on ``/odom`` (``nav_msgs/Odometry``, odom -> base_link) once per drive
cycle, the same transform on ``/tf`` when ``tf2_msgs`` is installed, and the drive's health
as JSON on ``/m4bt/drive/health`` every ``ros.health_period_s``.

Each command is dated by its DDS source timestamp (``ros.cmd_vel_age_from_source_stamp``):
its age when it arrives is subtracted from the drive's own monotonic clock, so a command that
reaches the node late (the process stalled, DDS retransmitted it) is as old as it really is
and cannot keep the wheels turning past the timeout; ``cmd_vel_stale`` counts those that
arrive already expired. A malformed command (NaN or infinite) is dropped and counted (health
``cmd_vel_dropped``). If this process dies the servos' Bus Watchdog stops them 100 ms later.
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import importlib.util
import json
import logging
import math
import sys
import threading
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any, TypedDict, cast

import numpy as np
from geometry_msgs.msg import TransformStamped, Twist
from nav_msgs.msg import Odometry
from rclpy.clock import Clock as RclpyClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.publisher import Publisher
from std_msgs.msg import String

from m4bt.clock import WallClock
from m4bt.config import M4Config
from m4bt.hardware.drive import DriveHealth, DriveStartupError, GroundDrive
from m4bt.hardware.dynamixel import DynamixelBus
from m4bt.hardware.kinematics import OdometryEstimate
from m4bt.ros import topics
from m4bt.ros.clock import RosClock
from m4bt.ros.conversions import Odometry2D, odometry_from_2d, quaternion_from_yaw, twist_to_twist2d
from m4bt.ros.drops import DropCounter
from m4bt.ros.node_main import add_node_arguments, run_node, split_ros_arguments
from m4bt.ros.qos import command_qos, state_qos
from m4bt.ros.runtime import RosRuntime

log = logging.getLogger(__name__)

_AGES_KEPT = 200
"""Commands whose age at arrival (DDS source stamp to callback) the health report summarises."""
HAS_TF2_MSGS = importlib.util.find_spec("tf2_msgs") is not None
"""odom -> base_link goes to ``/tf`` only when tf2_msgs is installed (the PyPI wheels lack it)."""

CONFIG_SECTIONS = ("drive", "ros")
"""Configuration sections that the drive node declares as ROS parameters."""


class MessageInfo(TypedDict):
    """What rclpy passes as a subscription callback's second argument (rmw_message_info_t)."""

    source_timestamp: int
    """When the publisher wrote the message, ns of system time."""
    received_timestamp: int
    """When DDS received it here, ns of system time."""


class DriveNode:
    """The ROS side of a started :class:`GroundDrive`: ``/cmd_vel`` in; ``/odom``, ``/tf``, health out.

    ``drive`` must use ``drive_clock`` (the clock that stamps its commands and odometry);
    ``node`` is spun by its owner (a :class:`~m4bt.ros.runtime.RosRuntime`).
    """

    def __init__(self, node: Node, drive: GroundDrive, drive_clock: WallClock, config: M4Config) -> None:
        self._node = node
        self._drive = drive
        self._drive_clock = drive_clock
        self._config = config
        self._ros_clock = node.get_clock()
        self.drops = DropCounter(
            f"{node.get_name()} {topics.CMD_VEL}", RosClock(self._ros_clock), config.ros.drop_warning_period_s
        )
        self._system_clock = RclpyClock(clock_type=ClockType.SYSTEM_TIME)
        """DDS source timestamps are system time: a command's age is measured on it."""
        self.commands_received = 0
        self.commands_stale = 0
        self._ages_ms: deque[float] = deque(maxlen=_AGES_KEPT)
        self.odometry_published = 0
        self._odometry_publisher = node.create_publisher(Odometry, topics.ODOM, state_qos(config.ros))
        self._tf_publisher: Publisher | None = None
        if HAS_TF2_MSGS:  # untested here: the PyPI wheels have no tf2_msgs
            from tf2_msgs.msg import TFMessage

            self._tf_publisher = node.create_publisher(TFMessage, topics.TF, state_qos(config.ros))
        self._health_publisher = node.create_publisher(String, topics.DRIVE_HEALTH, state_qos(config.ros))
        # rclpy passes a MessageInfo to a callback of two parameters (its type hints know one).
        on_cmd_vel = cast(Callable[[Twist], None], self._on_cmd_vel)
        node.create_subscription(Twist, topics.CMD_VEL, on_cmd_vel, command_qos(config.ros))
        node.create_timer(config.ros.health_period_s, self.publish_health)
        drive.add_odometry_listener(self._on_odometry)

    def _on_cmd_vel(self, msg: Twist, info: MessageInfo) -> None:
        twist = twist_to_twist2d(msg, self.drops)
        if twist is None:
            return
        self.commands_received += 1
        measured_s = (self._system_clock.now().nanoseconds - info["source_timestamp"]) * 1e-9
        self._ages_ms.append(measured_s * 1e3)
        age_s = 0.0
        if self._config.ros.cmd_vel_age_from_source_stamp:
            age_s = max(0.0, measured_s)
            if age_s > self._config.drive.command_timeout_s:
                self.commands_stale += 1
        self._drive.command(twist, self._drive_clock.now() - age_s)

    def _on_odometry(self, estimate: OdometryEstimate) -> None:
        """Publish one odometry sample (called by the drive loop, once per cycle)."""
        age_s = self._drive_clock.now() - estimate.stamp_s
        stamp_ns = self._ros_clock.now().nanoseconds - round(age_s * 1e9)
        ros = self._config.ros
        msg = odometry_from_2d(
            Odometry2D(
                pose=estimate.pose,
                twist=estimate.twist,
                stamp_s=stamp_ns * 1e-9,
                frame_id=ros.odom_frame,
                child_frame_id=ros.base_frame,
                pose_covariance=estimate.pose_covariance,
                twist_covariance=estimate.twist_covariance,
            )
        )
        self._odometry_publisher.publish(msg)
        self.odometry_published += 1
        if self._tf_publisher is not None:
            from tf2_msgs.msg import TFMessage

            transform = TransformStamped()
            transform.header = msg.header
            transform.child_frame_id = ros.base_frame
            transform.transform.translation.x = estimate.pose.x
            transform.transform.translation.y = estimate.pose.y
            transform.transform.rotation = quaternion_from_yaw(estimate.pose.yaw)
            self._tf_publisher.publish(TFMessage(transforms=[transform]))

    def health(self) -> dict[str, Any]:
        """The drive's health, the commands taken and dropped and the odometry sent, as JSON data."""
        return health_json(self._drive.health()) | {
            "cmd_vel_received": self.commands_received,
            "cmd_vel_stale": self.commands_stale,
            "cmd_vel_age_ms": _median_p95(list(self._ages_ms)),
            "cmd_vel_dropped": self.drops.counts,
            "odometry_published": self.odometry_published,
            "tf_published": self._tf_publisher is not None,
        }

    def publish_health(self) -> None:
        self._health_publisher.publish(String(data=json.dumps(self.health())))


def _median_p95(samples: list[float]) -> dict[str, float] | None:
    if not samples:
        return None
    return {"median": float(np.median(samples)), "p95": float(np.percentile(samples, 95))}


def health_json(health: DriveHealth) -> dict[str, Any]:
    """A :class:`DriveHealth` as JSON data: the state by name, NaN timings as null."""

    def plain(value: Any) -> Any:
        if isinstance(value, enum.Enum):
            return value.value
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, Mapping):
            return {str(key): plain(item) for key, item in value.items()}
        return value

    return {item.name: plain(getattr(health, item.name)) for item in dataclasses.fields(health)}


def main(argv: list[str]) -> int:
    """``m4bt ros drive``: run the drive node until SIGINT or SIGTERM; returns the exit status."""
    own, ros_arguments = split_ros_arguments(argv)
    parser = argparse.ArgumentParser(
        prog="m4bt ros drive",
        description="The ground drive as a ROS 2 node (dyn4wd_gs): /cmd_vel (geometry_msgs/Twist) drives "
        "the four Dynamixel wheel servos; publishes /odom at the drive rate, odom -> base_link on /tf "
        "(when tf2_msgs is installed) and /m4bt/drive/health (JSON).",
    )
    parser.add_argument("--port", default=None, help="serial device (default: drive.port)")
    parser.add_argument("--baud", type=int, default=None, help="baud rate (default: drive.baud_rate)")
    add_node_arguments(parser)
    args = parser.parse_args(own)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")

    def serve(ros: RosRuntime, config: M4Config, stop: threading.Event) -> int:
        given = {"port": args.port, "baud_rate": args.baud}
        drive_config = dataclasses.replace(
            config.drive, **{name: value for name, value in given.items() if value is not None}
        )
        config = dataclasses.replace(config, drive=drive_config)
        bus = DynamixelBus.from_config(drive_config)
        clock = WallClock()
        drive = GroundDrive(drive_config, bus, clock)
        node = DriveNode(ros.node, drive, clock, config)
        try:
            drive.start()
        except DriveStartupError as error:
            print(f"m4bt ros drive: error: {error}", file=sys.stderr, flush=True)
            bus.close()
            return 1
        print(
            json.dumps({"event": "started", "port": drive_config.port, "max_rpm": drive.health().max_rpm}),
            flush=True,
        )
        try:
            while not stop.wait(0.5):
                pass
        finally:
            drive.stop()
            bus.close()
            node.publish_health()
        return 0

    return run_node("m4bt ros drive", "m4bt_drive", args.mission, ros_arguments, CONFIG_SECTIONS, serve)
