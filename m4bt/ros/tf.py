"""``/tf`` and ``/tf_static`` on the robot: ``map`` -> ``odom`` -> ``base_link`` and the LiDAR mount.

The ROS 2 PyPI wheels have no ``tf2_msgs``; ``scripts/build_tf2_msgs.sh`` generates it from its
definition (docs/ros.md, "/tf on the robot"), and a system Jazzy install has it. Without it
:func:`tf_publisher` returns None and nothing goes to ``/tf``.

* ``odom`` -> ``base_link``: the wheel odometry (``m4bt ros drive``, every drive cycle);
* ``base_link`` -> ``body`` (static, ``/tf_static``): the LiDAR mount (``m4bt ros drive``);
* ``map`` -> ``odom``: the LIO pose composed with the inverse of the wheel odometry (the ROS
  backend of the executive, at each ``/Odometry``), as REP-105 has it.
"""

from __future__ import annotations

import importlib.util
import math
from typing import Any

from geometry_msgs.msg import TransformStamped
from rclpy.node import Node

from m4bt.config import RosConfig
from m4bt.ros.conversions import quaternion_from_yaw
from m4bt.ros.mount import LidarMount, matrix_to_quaternion
from m4bt.ros.qos import latched_qos, state_qos
from m4bt.types import Pose2D

HAS_TF2_MSGS = importlib.util.find_spec("tf2_msgs") is not None
"""True when tf2_msgs is importable (built by scripts/build_tf2_msgs.sh, or a system Jazzy)."""
TF = "/tf"
TF_STATIC = "/tf_static"
LIDAR_FRAME = "body"
"""FAST-LIO's name of the LiDAR frame (its ``/cloud_registered_body`` is in it)."""


def map_to_odom(map_base: Pose2D, odom_base: Pose2D) -> Pose2D:
    """The planar ``map`` -> ``odom`` transform: T_map_odom = T_map_base * T_odom_base^-1."""
    yaw = map_base.yaw - odom_base.yaw
    cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
    x = map_base.x - (cos_yaw * odom_base.x - sin_yaw * odom_base.y)
    y = map_base.y - (sin_yaw * odom_base.x + cos_yaw * odom_base.y)
    return Pose2D(x, y, math.atan2(math.sin(yaw), math.cos(yaw)))


def planar_transform(parent: str, child: str, stamp: Any, pose: Pose2D) -> TransformStamped:
    """A ``geometry_msgs/TransformStamped`` of a planar pose of ``child`` in ``parent``."""
    transform = TransformStamped()
    transform.header.stamp = stamp
    transform.header.frame_id = parent
    transform.child_frame_id = child
    transform.transform.translation.x = pose.x
    transform.transform.translation.y = pose.y
    transform.transform.rotation = quaternion_from_yaw(pose.yaw)
    return transform


class TfPublisher:
    """Publishes transforms on ``/tf`` and static ones on ``/tf_static`` (transient local)."""

    def __init__(self, node: Node, config: RosConfig) -> None:
        from tf2_msgs.msg import TFMessage

        self._message = TFMessage
        self._node = node
        self._dynamic = node.create_publisher(TFMessage, TF, state_qos(config))
        self._static = node.create_publisher(TFMessage, TF_STATIC, latched_qos())
        self.published = 0

    def publish(self, *transforms: TransformStamped) -> None:
        self._dynamic.publish(self._message(transforms=list(transforms)))
        self.published += 1

    def publish_mount(self, base_frame: str, mount: LidarMount) -> None:
        """The LiDAR mount, ``base_frame`` -> ``body``, once on ``/tf_static``."""
        transform = TransformStamped()
        transform.header.stamp = self._node.get_clock().now().to_msg()
        transform.header.frame_id = base_frame
        transform.child_frame_id = LIDAR_FRAME
        translation = transform.transform.translation
        translation.x, translation.y, translation.z = (float(v) for v in mount.translation)
        rotation = transform.transform.rotation
        rotation.x, rotation.y, rotation.z, rotation.w = matrix_to_quaternion(mount.rotation)
        self._static.publish(self._message(transforms=[transform]))


def tf_publisher(node: Node, config: RosConfig) -> TfPublisher | None:
    """A :class:`TfPublisher` when tf2_msgs is importable, else None."""
    return TfPublisher(node, config) if HAS_TF2_MSGS else None
