"""QoS profiles: sensors best effort, commands and state reliable, latched topics transient local."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from conftest import NodeProcess
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2

from m4bt.config import RosConfig
from m4bt.ros import topics
from m4bt.ros.qos import command_qos, fast_lio_qos, latched_qos, sensor_qos, state_qos
from m4bt.ros.runtime import RosRuntime

WORLD = Path(__file__).resolve().parent / "missions" / "system_world.yaml"


def test_profiles_take_their_depths_from_the_config() -> None:
    config = RosConfig(sensor_queue_depth=3, command_queue_depth=2, state_queue_depth=7)
    assert sensor_qos(config).depth == 3
    assert command_qos(config).depth == 2
    assert state_qos(config).depth == 7


def test_reliability_and_durability_per_use() -> None:
    config = RosConfig()
    assert sensor_qos(config).reliability is ReliabilityPolicy.BEST_EFFORT
    assert sensor_qos(config).durability is DurabilityPolicy.VOLATILE
    assert command_qos(config).reliability is ReliabilityPolicy.RELIABLE
    assert command_qos(config).durability is DurabilityPolicy.VOLATILE
    assert state_qos(config).reliability is ReliabilityPolicy.RELIABLE
    latched = latched_qos()
    assert latched.reliability is ReliabilityPolicy.RELIABLE
    assert latched.durability is DurabilityPolicy.TRANSIENT_LOCAL and latched.depth == 1


def test_the_simulated_fast_lio_publishes_as_fast_lio_does() -> None:
    profile = fast_lio_qos(RosConfig())
    assert profile.reliability is ReliabilityPolicy.RELIABLE
    assert profile.durability is DurabilityPolicy.VOLATILE and profile.depth == 20


def test_a_reliable_subscriber_like_rviz_gets_the_simulated_fast_lio(
    start_m4bt: Callable[..., NodeProcess], wait_for: Callable[..., None]
) -> None:
    sim = start_m4bt("ros", "sim", "--world", str(WORLD))
    received: dict[str, int] = {"odometry": 0, "cloud": 0}
    with RosRuntime("rviz_like") as ros:
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)  # RViz's default

        def count(name: str) -> Callable[[object], None]:
            def on_message(msg: object) -> None:
                received[name] += 1

            return on_message

        ros.node.create_subscription(Odometry, topics.LIO_ODOMETRY, count("odometry"), reliable)
        ros.node.create_subscription(PointCloud2, topics.CLOUD, count("cloud"), reliable)
        wait_for(lambda: min(received.values()) > 0, 120.0, lambda: f"{received}\n{sim.output()}")
