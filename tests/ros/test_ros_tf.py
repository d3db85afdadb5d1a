"""``/tf`` and ``/tf_static``: map -> odom -> base_link and the LiDAR mount (m4bt.ros.tf).

The transform composition is tested everywhere. Publishing needs tf2_msgs, which the PyPI
wheels lack: ``scripts/build_tf2_msgs.sh PREFIX`` generates it (docs/ros.md); with it on the
path (``PYTHONPATH=PREFIX/lib/python3.11/site-packages LD_LIBRARY_PATH=PREFIX/lib``) the
publishing test runs, across processes for the drive node. Where tf2_msgs is not importable,
one slow test builds it with the script into a temporary prefix and runs the publishing test in
a pytest of its own with that prefix on its paths (a process's library path is fixed at start).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from conftest import NodeProcess
from nav_msgs.msg import Odometry

from m4bt.config import M4Config
from m4bt.executive.mission import load_mission
from m4bt.ros import topics
from m4bt.ros.backend import RosBackend
from m4bt.ros.conversions import seconds_to_stamp
from m4bt.ros.mount import lidar_mount, matrix_to_quaternion
from m4bt.ros.qos import latched_qos, sensor_qos, state_qos
from m4bt.ros.runtime import RosRuntime
from m4bt.ros.tf import HAS_TF2_MSGS, LIDAR_FRAME, TF, TF_STATIC, map_to_odom
from m4bt.types import Pose2D

WaitFor = Callable[[Callable[[], bool], float, str | Callable[[], str]], None]
StartM4bt = Callable[..., NodeProcess]
StartPeer = Callable[..., subprocess.Popen[bytes]]
MISSIONS = Path(__file__).resolve().parent / "missions"
TIMEOUT_S = 30.0
needs_tf2_msgs = pytest.mark.skipif(
    not HAS_TF2_MSGS, reason="tf2_msgs not importable: build it with scripts/build_tf2_msgs.sh"
)


def _compose(a: Pose2D, b: Pose2D) -> Pose2D:
    cos_yaw, sin_yaw = math.cos(a.yaw), math.sin(a.yaw)
    return Pose2D(a.x + cos_yaw * b.x - sin_yaw * b.y, a.y + sin_yaw * b.x + cos_yaw * b.y, a.yaw + b.yaw)


def test_map_to_odom_composed_with_the_wheel_odometry_gives_the_lio_pose() -> None:
    map_base, odom_base = Pose2D(4.0, -1.0, 2.5), Pose2D(1.0, 2.0, -0.7)
    correction = map_to_odom(map_base, odom_base)
    composed = _compose(correction, odom_base)
    assert (composed.x, composed.y) == pytest.approx((map_base.x, map_base.y))
    assert math.remainder(composed.yaw - map_base.yaw, math.tau) == pytest.approx(0.0, abs=1e-12)
    assert map_to_odom(odom_base, odom_base) == pytest.approx(Pose2D(0.0, 0.0, 0.0))


@needs_tf2_msgs
def test_the_drive_publishes_odom_to_base_link_and_the_mount_and_the_executive_map_to_odom(
    start_m4bt: StartM4bt, start_peer: StartPeer, wait_for: WaitFor, tmp_path: Path
) -> None:
    from tf2_msgs.msg import TFMessage

    config = M4Config()
    link = str(tmp_path / "dxl")
    start_peer("emulate-servos", "--link", link, "--log", str(tmp_path / "servos.log"), "--timeout-s", "60")
    wait_for(lambda: Path(link).exists(), TIMEOUT_S, "the emulator's pty")
    drive = start_m4bt("ros", "drive", "--port", link)
    frames: dict[tuple[str, str], Any] = {}
    static: dict[tuple[str, str], Any] = {}

    def collect(into: dict[tuple[str, str], Any]) -> Callable[[TFMessage], None]:
        def on_tf(msg: TFMessage) -> None:
            for transform in msg.transforms:
                into[(transform.header.frame_id, transform.child_frame_id)] = transform.transform

        return on_tf

    backend = RosBackend(load_mission(MISSIONS / "ros_executive.yaml"))
    try:
        with RosRuntime("test_tf_listener") as ros:
            ros.node.create_subscription(TFMessage, TF, collect(frames), state_qos(config.ros))
            ros.node.create_subscription(TFMessage, TF_STATIC, collect(static), latched_qos())
            wait_for(
                lambda: ("odom", "base_link") in frames and ("base_link", LIDAR_FRAME) in static,
                TIMEOUT_S,
                lambda: f"odom -> base_link and the mount ({list(frames)}, {list(static)})\n{drive.output()}",
            )
            mount = static[("base_link", LIDAR_FRAME)]
            assert (mount.translation.x, mount.translation.y, mount.translation.z) == pytest.approx(
                tuple(lidar_mount(config).translation)
            )
            rotation = (mount.rotation.x, mount.rotation.y, mount.rotation.z, mount.rotation.w)
            assert rotation == pytest.approx(matrix_to_quaternion(lidar_mount(config).rotation))
            # The executive: the drive's /odom (at rest at the odom origin) and a LIO pose give
            # map -> odom, here the LIO pose itself.
            lio = ros.node.create_publisher(Odometry, topics.LIO_ODOMETRY, sensor_qos(config.ros))
            map_base = Pose2D(3.0, 2.0, 1.0)
            sensor = lidar_mount(config).sensor_pose(map_base)
            message = Odometry()
            message.header.frame_id, message.child_frame_id = "camera_init", "body"
            position, orientation = message.pose.pose.position, message.pose.pose.orientation
            position.x, position.y, position.z = sensor.position
            orientation.x, orientation.y, orientation.z, orientation.w = sensor.orientation

            def map_to_odom_published() -> bool:
                message.header.stamp = seconds_to_stamp(backend.clock.now())
                lio.publish(message)
                backend.spin_for(0.1)
                return ("map", "odom") in frames

            wait_for(map_to_odom_published, TIMEOUT_S, "map -> odom from the executive")
            correction = frames[("map", "odom")]
            rotation = correction.rotation
            yaw = 2.0 * math.atan2(rotation.z, rotation.w)
            assert (correction.translation.x, correction.translation.y, yaw) == pytest.approx(
                (map_base.x, map_base.y, map_base.yaw), abs=0.01
            )
    finally:
        backend.close()


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.skipif(HAS_TF2_MSGS, reason="tf2_msgs is importable: the publishing test runs itself")
def test_tf2_msgs_builds_here_and_the_nodes_publish_tf_with_it(tmp_path: Path) -> None:
    root = Path(__file__).resolve().parents[2]
    prefix = tmp_path / "tf2_msgs"
    built = subprocess.run(
        ["bash", str(root / "scripts" / "build_tf2_msgs.sh"), str(prefix)],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
        env={**os.environ, "PYTHON": sys.executable},
    )
    assert built.returncode == 0, built.stdout[-3000:] + built.stderr[-3000:]
    (site,) = prefix.glob("lib/python3*/site-packages")
    paths = {
        variable: os.pathsep.join(filter(None, [str(first), os.environ.get(variable)]))
        for variable, first in (("PYTHONPATH", site), ("LD_LIBRARY_PATH", prefix / "lib"))
    }
    name = "test_the_drive_publishes_odom_to_base_link_and_the_mount_and_the_executive_map_to_odom"
    inner = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"{__file__}::{name}"],
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
        cwd=root,
        env={**os.environ, **paths},
    )
    assert inner.returncode == 0 and "1 passed" in inner.stdout, inner.stdout[-4000:] + inner.stderr[-2000:]
