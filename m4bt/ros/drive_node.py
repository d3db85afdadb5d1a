"""``m4bt ros drive``: the ground drive as a ROS 2 node (the thesis's ``dyn4wd_gs``).

Subscribes ``/cmd_vel`` (``geometry_msgs/Twist``) and hands each command to
:class:`~m4bt.hardware.drive.GroundDrive`, which drives the four Dynamixel wheel servos at
50 Hz and stops them 300 ms after the last command (``drive.command_timeout_s``). Publishes
the wheel odometry on ``/odom`` (``nav_msgs/Odometry``, odom -> base_link) once per drive
cycle, the same transform on ``/tf`` and the LiDAR mount on ``/tf_static`` when ``tf2_msgs`` is
importable (:mod:`m4bt.ros.tf`), and the drive's health
as JSON on ``/m4bt/drive/health`` every ``ros.health_period_s``.

The transform joints (``morphology.joint_ids``) share the bus, the port and the 50 Hz loop:
:class:`~m4bt.hardware.morphology.Morphology` moves them in Position Control Mode, stepped
by the drive loop, and the node serves the transform requests of the ROS backend
(:mod:`m4bt.ros.robot_commands`; flights are ``m4bt ros flight``'s). A transform is refused
(TRANSFORM_REFUSED) while the wheels move (wheels just stopped get
``morphology.wheel_settle_s`` to come to rest); ``/cmd_vel`` is ignored (and counted) while
the joints move; a transform not done in ``morphology.transform_timeout_s`` fails with
TRANSFORM_TIMEOUT. The joint angles go to ``/joint_states`` (``sensor_msgs/JointState``,
radians) at the drive rate and into the health report. ``--no-joints`` drives the wheels alone.
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import json
import logging
import math
import sys
import threading
from collections import deque
from collections.abc import Callable, Mapping
from concurrent.futures import Future
from typing import Any, TypedDict, cast

import numpy as np
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.clock import Clock as RclpyClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.publisher import Publisher
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from m4bt.clock import WallClock
from m4bt.config import M4Config
from m4bt.hardware.drive import DriveHealth, DriveStartupError, GroundDrive
from m4bt.hardware.dynamixel import DynamixelBus
from m4bt.hardware.kinematics import MOTOR_NAMES, OdometryEstimate
from m4bt.hardware.morphology import Morphology, MorphologyStartupError, TransformError
from m4bt.ros import topics
from m4bt.ros.clock import RosClock
from m4bt.ros.conversions import Odometry2D, odometry_from_2d, twist_to_twist2d
from m4bt.ros.drops import DropCounter
from m4bt.ros.mount import lidar_mount
from m4bt.ros.node_main import add_node_arguments, run_node, split_ros_arguments
from m4bt.ros.qos import command_qos, state_qos
from m4bt.ros.robot_commands import COMMAND_PERIOD_S, RobotCommandServer
from m4bt.ros.runtime import RosRuntime
from m4bt.ros.tf import planar_transform, tf_publisher
from m4bt.types import Mode, ReasonCode

log = logging.getLogger(__name__)

_AGES_KEPT = 200
"""Commands whose age at arrival (DDS source stamp to callback) the health report summarises."""

CONFIG_SECTIONS = ("robot", "drive", "morphology", "ros")
"""Configuration sections that the drive node declares as ROS parameters (``robot``: the track and
wheels, the LiDAR mount it publishes)."""


class MessageInfo(TypedDict):
    """What rclpy passes as a subscription callback's second argument (rmw_message_info_t)."""

    source_timestamp: int
    """When the publisher wrote the message, ns of system time."""
    received_timestamp: int
    """When DDS received it here, ns of system time."""


JOINT_NAMES = tuple(f"{name.replace('-', '_')}_fold_joint" for name in MOTOR_NAMES)
"""``/joint_states`` names of four transform joints, in ``morphology.joint_ids`` order (another
count of joints is named ``fold_joint_ID``)."""


class JointsOnBus:
    """The transform requests' target on the robot: the joints beside the wheels on one bus.

    :meth:`mode` is the mode the joints last reached (between modes, the one before: ground
    until a transform has completed, when the joints started in neither position).
    """

    def __init__(self, morphology: Morphology) -> None:
        self._morphology = morphology
        self._last_mode = morphology.mode() or Mode.GROUND

    def mode(self) -> Mode:
        reached = self._morphology.mode()
        if reached is not None:
            self._last_mode = reached
        return self._last_mode

    def transform(self, to_mode: Mode) -> Future[bool]:
        return self._morphology.transform(to_mode)

    def fly_to(self, x: float, y: float) -> Future[bool]:
        future: Future[bool] = Future()
        future.set_exception(TransformError(ReasonCode.FLIGHT_FAILED, "the drive node does not fly"))
        return future

    def cancel_flight(self) -> bool:
        return False  # the drive node does not fly (its server serves no flights)


class DriveNode:
    """The ROS side of a started :class:`GroundDrive`: ``/cmd_vel`` in; ``/odom``, ``/tf``, health out.

    ``drive`` must use ``drive_clock`` (the clock that stamps its commands and odometry);
    ``node`` is spun by its owner (a :class:`~m4bt.ros.runtime.RosRuntime`).
    """

    def __init__(
        self,
        node: Node,
        drive: GroundDrive,
        drive_clock: WallClock,
        config: M4Config,
        morphology: Morphology | None = None,
    ) -> None:
        self._node = node
        self._morphology = morphology
        self.commands_during_transform = 0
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
        self._tf = tf_publisher(node, config.ros)
        """odom -> base_link on ``/tf`` and the LiDAR mount on ``/tf_static``, with tf2_msgs (m4bt.ros.tf)."""
        if self._tf is not None:
            self._tf.publish_mount(config.ros.base_frame, lidar_mount(config))
        self._health_publisher = node.create_publisher(String, topics.DRIVE_HEALTH, state_qos(config.ros))
        # rclpy passes a MessageInfo to a callback of two parameters (its type hints know one).
        on_cmd_vel = cast(Callable[[Twist], None], self._on_cmd_vel)
        node.create_subscription(Twist, topics.CMD_VEL, on_cmd_vel, command_qos(config.ros))
        node.create_timer(config.ros.health_period_s, self.publish_health)
        drive.add_odometry_listener(self._on_odometry)
        self._joint_publisher: Publisher | None = None
        if morphology is not None:
            self._joint_publisher = node.create_publisher(
                JointState, topics.JOINT_STATES, state_qos(config.ros)
            )
            server = RobotCommandServer(node, config.ros, JointsOnBus(morphology), actions=("transform",))
            node.create_timer(COMMAND_PERIOD_S, server.poll)

    def _on_cmd_vel(self, msg: Twist, info: MessageInfo) -> None:
        twist = twist_to_twist2d(msg, self.drops)
        if twist is None:
            return
        self.commands_received += 1
        if self._morphology is not None and self._morphology.joints_moving:
            self.commands_during_transform += 1
            return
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
        if self._tf is not None:
            self._tf.publish(
                planar_transform(ros.odom_frame, ros.base_frame, msg.header.stamp, estimate.pose)
            )
        self._publish_joints(msg.header.stamp)

    def _publish_joints(self, stamp: Any) -> None:
        angles = None if self._morphology is None else self._morphology.angles_deg()
        if self._joint_publisher is None or angles is None:
            return
        msg = JointState()
        msg.header.stamp = stamp
        msg.name = (
            list(JOINT_NAMES) if len(angles) == len(JOINT_NAMES) else [f"fold_joint_{i}" for i in angles]
        )
        msg.position = [math.radians(degrees) for degrees in angles.values()]
        self._joint_publisher.publish(msg)

    def health(self) -> dict[str, Any]:
        """The drive's health, the commands taken and dropped and the odometry sent, as JSON data."""
        return health_json(self._drive.health()) | {
            "cmd_vel_received": self.commands_received,
            "cmd_vel_stale": self.commands_stale,
            "cmd_vel_age_ms": _median_p95(list(self._ages_ms)),
            "cmd_vel_dropped": self.drops.counts,
            "odometry_published": self.odometry_published,
            "tf_published": self._tf is not None,
            "cmd_vel_ignored_while_transforming": self.commands_during_transform,
            "joints": self._joints_health(),
        }

    def _joints_health(self) -> dict[str, Any] | None:
        if self._morphology is None:
            return None
        mode = self._morphology.mode()
        angles = self._morphology.angles_deg() or {}
        return {
            "mode": None if mode is None else mode.value,
            "transforming": self._morphology.busy,
            "angles_deg": {str(dxl_id): round(degrees, 2) for dxl_id, degrees in angles.items()},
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
        "the four Dynamixel wheel servos; the transform joints on the same bus serve the executive's "
        "transform requests; publishes /odom at the drive rate, /joint_states, odom -> base_link on /tf "
        "(when tf2_msgs is installed) and /m4bt/drive/health (JSON).",
    )
    parser.add_argument(
        "--no-joints",
        action="store_true",
        help="drive the wheels only: no transform joints on the bus, transform requests not served",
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
        drive = GroundDrive(drive_config, config.robot, bus, clock)
        morphology = None
        if not args.no_joints:
            morphology = Morphology(config.morphology, bus, clock, drive.wheels_moving, external_loop=True)
        node = DriveNode(ros.node, drive, clock, config, morphology)
        try:
            if morphology is not None:  # the joints first: their start-up has the bus to itself
                morphology.start()
            drive.start()
            if morphology is not None:
                drive.add_cycle_hook(morphology.poll)
        except (DriveStartupError, MorphologyStartupError) as error:
            print(f"m4bt ros drive: error: {error}", file=sys.stderr, flush=True)
            drive.stop()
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
            if morphology is not None:
                morphology.stop(torque_off=False)
            drive.stop()
            bus.close()
            node.publish_health()
        return 0

    return run_node("m4bt ros drive", "m4bt_drive", args.mission, ros_arguments, CONFIG_SECTIONS, serve)
