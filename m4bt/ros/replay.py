"""``m4bt replay RUN_FOLDER --ros``: the recorded topics of ``run.mcap`` published over ROS 2.

Each message goes out as the CDR bytes it was recorded with (``Publisher.publish`` of
serialized bytes), at its recorded pace divided by ``rate`` (1 = real time), so that RViz and
Foxglove show the run. The maps go out latched (transient local), the rest with the state
QoS of the nodes. A topic whose message package is not installed (``tf2_msgs`` is not in
m4bt's ``[ros]`` extra) is skipped and named. DDS stays local as for every m4bt node
(``m4bt ros env``); the node's ROS arguments come from the command line (``--ros-args ...``).
"""

from __future__ import annotations

import importlib
import sys
import time
from typing import Any

from m4bt.config import M4Config
from m4bt.observe.replay import RunLog
from m4bt.ros.qos import latched_qos, state_qos
from m4bt.ros.runtime import RosRuntime

LATCHED_TOPICS = ("/m4bt/costmap", "/m4bt/traversability", "/m4bt/elevation", "/m4bt/path")


def message_type(schema_name: str) -> Any | None:
    """The rclpy message class of ``package/Type`` (None when its package is not installed)."""
    package, _, name = schema_name.partition("/")
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError):
        return None


def publish_run(
    log: RunLog, rate: float = 1.0, wait_subscriber_s: float = 1.0, node_name: str = "m4bt_replay"
) -> int:
    """Publish every message of ``log`` at ``rate`` times its pace; returns how many went out.

    Publishing starts once some topic has a subscriber, or after ``wait_subscriber_s`` (DDS
    discovery takes a moment; what goes out before a subscriber matched is not seen).
    """
    if rate <= 0:
        raise ValueError(f"rate must be > 0, got {rate}")
    config = M4Config().ros
    sent = 0
    with RosRuntime(node_name, arguments=sys.argv) as ros:
        publishers: dict[str, Any] = {}
        skipped: set[str] = set()
        for message in log.messages:
            if message.topic in publishers or message.topic in skipped:
                continue
            kind = message_type(message.schema)
            if kind is None:
                skipped.add(message.topic)
                continue
            qos = latched_qos() if message.topic in LATCHED_TOPICS else state_qos(config)
            publishers[message.topic] = ros.node.create_publisher(kind, message.topic, qos)
        for topic in sorted(skipped):
            print(f"m4bt replay: {topic} skipped (its message package is not installed)", file=sys.stderr)
        deadline_s = time.monotonic() + wait_subscriber_s
        while time.monotonic() < deadline_s and not any(
            publisher.get_subscription_count() > 0 for publisher in publishers.values()
        ):
            time.sleep(0.02)
        start_wall_s = time.monotonic()
        first_ns = log.messages[0].log_time_ns if log.messages else 0
        for message in log.messages:
            publisher = publishers.get(message.topic)
            if publisher is None:
                continue
            due_s = start_wall_s + (message.log_time_ns - first_ns) / 1e9 / rate
            wait_s = due_s - time.monotonic()
            if wait_s > 0:
                time.sleep(wait_s)
            publisher.publish(message.data)
            sent += 1
        print(f"m4bt replay: published {sent} messages on {len(publishers)} topics", file=sys.stderr)
    return sent
