"""Quality-of-service profiles of m4bt's topics.

====================  ===========  ===============  ==============================================
profile               reliability  durability       used for
====================  ===========  ===============  ==============================================
:func:`sensor_qos`    best effort  volatile         point clouds, LIO odometry (inputs)
:func:`fast_lio_qos`  reliable     volatile         the simulated FAST-LIO's outputs (as FAST-LIO)
:func:`command_qos`   reliable     volatile         ``/cmd_vel``: only the newest counts
:func:`state_qos`     reliable     volatile         ``/odom``, path, tree, timings
:func:`latched_qos`   reliable     transient local  ``/m4bt/costmap`` (a late RViz gets it), mode,
                                                    mission result
====================  ===========  ===============  ==============================================

A best-effort subscription matches both reliable and best-effort publishers, so m4bt
can read FAST-LIO's topics whatever QoS it publishes them with.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from m4bt.config import RosConfig


def sensor_qos(config: RosConfig) -> QoSProfile:
    """Best effort, volatile, the newest ``sensor_queue_depth`` samples (as rclpy's sensor-data QoS)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=config.sensor_queue_depth,
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.VOLATILE,
    )


def fast_lio_qos(config: RosConfig) -> QoSProfile:
    """Reliable, volatile, the newest ``fast_lio_queue_depth`` (20): what FAST-LIO's ROS 2 port
    publishes ``/Odometry`` and ``/cloud_registered_body`` with, so that RViz's default (reliable)
    subscriptions and m4bt's best-effort ones both receive the simulated FAST-LIO."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=config.fast_lio_queue_depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def command_qos(config: RosConfig) -> QoSProfile:
    """Reliable, volatile, the newest ``command_queue_depth`` commands: a stale command is never replayed."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=config.command_queue_depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def state_qos(config: RosConfig) -> QoSProfile:
    """Reliable, volatile, the newest ``state_queue_depth`` messages."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=config.state_queue_depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def latched_qos() -> QoSProfile:
    """Reliable, transient local, depth 1: a subscriber that joins late gets the latest message.

    Map servers publish maps this way, and RViz's map display subscribes so.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
