"""Figures of m4bt's ROS nodes, each node in its own process on real DDS (part of ``m4bt bench ros``).

* ``cloud_to_costmap_ms``: from publishing a 20,000-point cloud (with its ``/Odometry``, 10 Hz,
  as FAST-LIO) to receiving the first ``/m4bt/costmap`` stamped with it, median and p95. It
  includes the wait for the 2 Hz publish timer; ``perception_update_ms`` is the pipeline alone
  (the node's own timings). Clouds that arrive while one is processed are skipped by the node;
  ``clouds_mapped`` of ``clouds_published`` made it into a costmap.
* ``cmd_vel_latency_ms``: from publishing a ``/cmd_vel`` to the new Goal Velocity on the
  servos (``m4bt ros drive`` on the Dynamixel emulator), median and p95; ``cmd_vel_dds_ms`` is
  the DDS part (the command's age when the drive node's callback runs, by its source stamp).
* ``executive_tick_jitter_ms``: p99 of |tick interval - period| of ``m4bt ros executive`` at
  10 Hz while it drives ``m4bt ros sim`` toward a goal (from the executive's own health).
"""

from __future__ import annotations

import contextlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from m4bt.config import M4Config
from m4bt.types import CostGrid, Pose2D, Twist2D

if TYPE_CHECKING:
    from m4bt.ros.environment import DdsEnvironment
    from m4bt.ros.runtime import RosRuntime

_REPO_ROOT = Path(__file__).resolve().parent.parent
_START_TIMEOUT_S = 90.0


@contextlib.contextmanager
def m4bt_process(
    environment: DdsEnvironment, log: Path, *arguments: str
) -> Iterator[subprocess.Popen[bytes]]:
    """``python -m m4bt ARGUMENTS`` in ``environment``, output to ``log``; SIGTERM (SIGKILL) at the end."""
    child = environment.for_child()
    path = child.get("PYTHONPATH")
    child["PYTHONPATH"] = str(_REPO_ROOT) if not path else f"{_REPO_ROOT}{os.pathsep}{path}"
    with log.open("wb") as output:
        process = subprocess.Popen(
            [sys.executable, "-m", "m4bt", *arguments],
            env=child,
            cwd=_REPO_ROOT,
            stdout=output,
            stderr=output,
        )
    try:
        yield process
    finally:
        process.terminate()
        try:
            process.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def _wait(condition: Callable[[], bool], timeout_s: float, what: str, log: Path | None = None) -> None:
    deadline_s = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline_s:
            tail = log.read_text(errors="replace")[-2000:] if log is not None and log.exists() else ""
            raise RuntimeError(f"timed out after {timeout_s} s waiting for {what}\n{tail}")
        time.sleep(0.01)


def _collect(into: list[dict[str, Any]]) -> Callable[[Any], None]:
    """A callback that appends each ``std_msgs/String``'s JSON to ``into``."""

    def on_json(msg: Any) -> None:
        into.append(json.loads(msg.data))

    return on_json


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _median_p95(samples: list[float]) -> tuple[float, float]:
    return statistics.median(samples), float(np.percentile(np.asarray(samples), 95))


# --------------------------------------------------------------------------- cloud -> costmap


def cloud_to_costmap(environment: DdsEnvironment, folder: Path, duration_s: float) -> dict[str, Any]:
    """Publish clouds at 10 Hz to a perception node for ``duration_s``; time their costmaps."""
    from nav_msgs.msg import OccupancyGrid, Odometry
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import String

    from benchmarks.perception_reference import synthetic_scan
    from m4bt.ros import topics
    from m4bt.ros.conversions import seconds_to_stamp, xyz_to_pointcloud2
    from m4bt.ros.mount import lidar_mount
    from m4bt.ros.qos import latched_qos, state_qos
    from m4bt.ros.runtime import RosRuntime

    config = M4Config()
    mount = lidar_mount(config)
    pose = Pose2D(0.0, 0.0, 0.0)
    sensor = mount.sensor_pose(pose)
    points = mount.points_to_sensor(synthetic_scan(np.random.default_rng(5), pose))
    sent_s: dict[int, float] = {}
    latencies_ms: dict[int, float] = {}
    timings: list[dict[str, Any]] = []
    log = folder / "perception.log"
    with (
        m4bt_process(
            environment, log, "ros", "perception", "--ros-args", "-p", "perception.torch_threads:=1"
        ),
        RosRuntime("m4bt_bench_cloud_source") as ros,
    ):

        def on_costmap(msg: OccupancyGrid) -> None:
            stamp_ns = _stamp_ns(msg.header.stamp)
            if stamp_ns in sent_s and stamp_ns not in latencies_ms:
                latencies_ms[stamp_ns] = (time.monotonic() - sent_s[stamp_ns]) * 1e3

        ros.node.create_subscription(OccupancyGrid, topics.COSTMAP, on_costmap, latched_qos())
        ros.node.create_subscription(
            String, topics.PERCEPTION_TIMINGS, _collect(timings), state_qos(config.ros)
        )
        clouds = ros.node.create_publisher(PointCloud2, topics.CLOUD, state_qos(config.ros))
        lio = ros.node.create_publisher(Odometry, topics.LIO_ODOMETRY, state_qos(config.ros))
        _wait(
            lambda: clouds.get_subscription_count() > 0 and lio.get_subscription_count() > 0,
            _START_TIMEOUT_S,
            "the perception node",
            log,
        )
        period_s = 1.0 / config.sim.lidar_scan_rate_hz
        end_s = time.monotonic() + duration_s
        while time.monotonic() < end_s:
            now_s = ros.node.get_clock().now().nanoseconds * 1e-9
            stamp = seconds_to_stamp(now_s)
            odometry = Odometry()
            odometry.header.stamp, odometry.header.frame_id, odometry.child_frame_id = (
                stamp,
                "camera_init",
                "body",
            )
            position, orientation = odometry.pose.pose.position, odometry.pose.pose.orientation
            position.x, position.y, position.z = sensor.position
            orientation.x, orientation.y, orientation.z, orientation.w = sensor.orientation
            sent_s[_stamp_ns(stamp)] = time.monotonic()
            lio.publish(odometry)
            clouds.publish(xyz_to_pointcloud2(points, "body", stamp))
            time.sleep(period_s)
        time.sleep(2.0 / config.costmap.publish_rate_hz)
    if not latencies_ms or not timings:
        raise RuntimeError(f"no costmap came back for the clouds\n{log.read_text(errors='replace')[-2000:]}")
    median_ms, p95_ms = _median_p95(list(latencies_ms.values()))
    last = timings[-1]
    return {
        "cloud_to_costmap_ms": round(median_ms, 1),
        "cloud_to_costmap_p95_ms": round(p95_ms, 1),
        "perception_update_ms": round(last["total_median_ms"], 1),
        "perception_update_p95_ms": round(last["total_p95_ms"], 1),
        "cloud_points": len(points),
        "clouds_published": len(sent_s),
        "clouds_mapped": len(latencies_ms),
        "perception_device": last["device"],
    }


# --------------------------------------------------------------------------- cmd_vel -> bus


def cmd_vel_latency(environment: DdsEnvironment, folder: Path, samples: int) -> dict[str, Any]:
    """Publish ``samples`` distinct commands to a drive node on the emulator; time each to the bus."""
    from geometry_msgs.msg import Twist
    from std_msgs.msg import String

    from m4bt.hardware.emulator import FIELDS, DynamixelEmulator
    from m4bt.hardware.kinematics import DifferentialKinematics
    from m4bt.ros import topics
    from m4bt.ros.conversions import twist2d_to_twist
    from m4bt.ros.qos import command_qos, state_qos
    from m4bt.ros.runtime import RosRuntime

    config = M4Config()
    ids = config.drive.motor_ids
    kinematics = DifferentialKinematics(config.drive, config.robot)
    limit = next(item.default for item in FIELDS if item.name == "velocity_limit")
    max_rpm = kinematics.rpm_limit_of_register(limit)
    link = str(folder / "dxl")
    log = folder / "drive.log"
    health: list[dict[str, Any]] = []
    latencies_ms: list[float] = []
    with (
        DynamixelEmulator(ids, config=config, link_path=link) as emulator,
        m4bt_process(environment, log, "ros", "drive", "--port", link, "--no-joints"),
        RosRuntime("m4bt_bench_cmd_vel_source") as ros,
    ):
        ros.node.create_subscription(String, topics.DRIVE_HEALTH, _collect(health), state_qos(config.ros))
        publisher = ros.node.create_publisher(Twist, topics.CMD_VEL, command_qos(config.ros))
        _wait(lambda: publisher.get_subscription_count() > 0, _START_TIMEOUT_S, "the drive node", log)
        for index in range(samples):
            twist = Twist2D(0.05 + 0.01 * (index % 10), 0.0)  # each differs from the one before
            expected = kinematics.to_velocity_units(kinematics.wheel_command(twist, max_rpm), limit)[0]
            sent_s = time.monotonic()
            publisher.publish(twist2d_to_twist(twist))
            written = _first_write(emulator, ids[0], expected, sent_s, timeout_s=1.0)
            if written is not None:
                latencies_ms.append((written - sent_s) * 1e3)
            time.sleep(0.05 + 0.02 * np.random.default_rng(index).random())  # random phase against the loop
        _wait(
            lambda: bool(health) and health[-1]["cmd_vel_age_ms"] is not None, 5.0, "the drive's health", log
        )
    if not latencies_ms:
        raise RuntimeError(f"no command reached the servos\n{log.read_text(errors='replace')[-2000:]}")
    median_ms, p95_ms = _median_p95(latencies_ms)
    ages = health[-1]["cmd_vel_age_ms"]
    return {
        "cmd_vel_latency_ms": round(median_ms, 2),
        "cmd_vel_latency_p95_ms": round(p95_ms, 2),
        "cmd_vel_dds_ms": round(ages["median"], 3),
        "cmd_vel_dds_p95_ms": round(ages["p95"], 3),
        "cmd_vel_samples": len(latencies_ms),
        "cmd_vel_sent": samples,
    }


def _first_write(emulator: Any, dxl_id: int, value: int, after_s: float, timeout_s: float) -> float | None:
    deadline_s = time.monotonic() + timeout_s
    while time.monotonic() < deadline_s:
        hits = [t for t, v in list(emulator.servo(dxl_id).goal_velocity_log) if t >= after_s and v == value]
        if hits:
            return float(hits[0])
        time.sleep(0.001)
    return None


# --------------------------------------------------------------------------- tick jitter


def executive_tick_jitter(environment: DdsEnvironment, folder: Path, duration_s: float) -> dict[str, Any]:
    """Run the executive (10 Hz) driving the simulated robot for ``duration_s``; its tick timing."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import OccupancyGrid
    from std_msgs.msg import String

    from m4bt.ros import topics
    from m4bt.ros.conversions import costgrid_to_occupancy_grid
    from m4bt.ros.qos import latched_qos, state_qos
    from m4bt.ros.runtime import RosRuntime

    config = M4Config()
    world = folder / "world.yaml"
    world.write_text("world:\n  preset: flat\n  start: {x: 2.0, y: 5.0, yaw_rad: 0.0}\n")
    mission = folder / "mission.yaml"
    mission.write_text(
        json.dumps(
            {
                "tree": str(_REPO_ROOT / "trees" / "default.yaml"),
                "config": {"ros": {"executive_perception": "remote"}},
                "goals": [[8.0, 5.0]],
                "backend": "ros",
            }
        )
    )
    health: list[dict[str, Any]] = []
    sim_log, executive_log = folder / "sim.log", folder / "executive.log"
    with (
        m4bt_process(environment, sim_log, "ros", "sim", "--world", str(world)),
        m4bt_process(
            environment, executive_log, "ros", "executive", "--mission", str(mission), "--wait-for-goal"
        ),
        RosRuntime("m4bt_bench_goal_source") as ros,
    ):
        ros.node.create_subscription(String, topics.EXECUTIVE_HEALTH, _collect(health), state_qos(config.ros))
        costmap = ros.node.create_publisher(OccupancyGrid, topics.COSTMAP, latched_qos())
        costmap.publish(
            costgrid_to_occupancy_grid(_free_floor(config), "map", ros.node.get_clock().now().to_msg())
        )
        goals = ros.node.create_publisher(PoseStamped, topics.GOAL_POSE, state_qos(config.ros))
        _wait(lambda: goals.get_subscription_count() > 0, _START_TIMEOUT_S, "the executive", executive_log)
        _wait(
            lambda: bool(health) and health[-1]["costmaps_received"],
            _START_TIMEOUT_S,
            "the costmap",
            executive_log,
        )
        _send_until(ros, goals, health, Pose2D(8.0, 5.0, 0.0))
        time.sleep(duration_s)
        _wait(lambda: health[-1]["tick_intervals"] > 0, 5.0, "the tick timing", executive_log)
    last = health[-1]
    return {
        "executive_tick_jitter_ms": round(last["tick_jitter_p99_ms"], 2),
        "executive_tick_period_ms": round(last["tick_period_mean_ms"], 2),
        "executive_ticks": last["tick_intervals"] + 1,
        "executive_tick_rate_hz": config.executive.tick_rate_hz,
    }


def _free_floor(config: M4Config) -> CostGrid:
    costmap = config.costmap
    cells = round(costmap.size_m / costmap.resolution_m)
    return CostGrid(
        np.zeros((cells, cells), dtype=np.int8), costmap.resolution_m, costmap.origin_x_m, costmap.origin_y_m
    )


def _send_until(ros: RosRuntime, goals: Any, health: list[dict[str, Any]], goal: Pose2D) -> None:
    """Publish the goal once a second until the executive reports a run."""
    from m4bt.ros.conversions import pose2d_to_pose_stamped

    deadline_s = time.monotonic() + _START_TIMEOUT_S
    while not (health and health[-1]["runs"] > 0):
        if time.monotonic() > deadline_s:
            raise RuntimeError("the executive did not start a mission")
        goals.publish(pose2d_to_pose_stamped(goal, "map", ros.node.get_clock().now().to_msg()))
        time.sleep(1.0)


def node_figures(
    environment: DdsEnvironment, parts: list[str], durations: dict[str, float]
) -> dict[str, Any]:
    """The figures of ``parts`` (``cloud``, ``cmd_vel``, ``tick``, ``transform``, ``flight``), each in a
    fresh temporary folder."""
    from benchmarks.ros_robot import flight_figures, transform_figures

    figures: dict[str, Any] = {}
    runners: dict[str, Callable[[Path], dict[str, Any]]] = {
        "cloud": lambda folder: cloud_to_costmap(environment, folder, durations["cloud"]),
        "cmd_vel": lambda folder: cmd_vel_latency(environment, folder, int(durations["cmd_vel"])),
        "tick": lambda folder: executive_tick_jitter(environment, folder, durations["tick"]),
        "transform": lambda folder: transform_figures(environment, folder, int(durations["transform"])),
        "flight": lambda folder: flight_figures(environment, folder, int(durations["flight"])),
    }
    for part in parts:
        with tempfile.TemporaryDirectory(prefix=f"m4bt-bench-ros-{part}-") as folder:
            figures |= runners[part](Path(folder))
    figures["load_average_1min"] = round(os.getloadavg()[0], 2)
    return figures
