"""The pieces of the ROS backend in this process: the mount, the robot over topics, robot commands, goals."""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO_ROOT, child_environment
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String

from m4bt.clock import ManualClock
from m4bt.config import M4Config
from m4bt.executive.mission import load_mission
from m4bt.ros import topics
from m4bt.ros.backend import RosBackend, RosRobot, path_message
from m4bt.ros.clock import RosClock
from m4bt.ros.conversions import Odometry2D, odometry_from_2d, pose2d_to_pose_stamped, xyz_to_pointcloud2
from m4bt.ros.drops import DropCounter, DropReason
from m4bt.ros.executive_node import ExecutiveNode
from m4bt.ros.mount import LidarMount, SensorPose, lidar_mount
from m4bt.ros.qos import state_qos
from m4bt.ros.robot_commands import RobotCommandClient, RobotCommandServer, failure_reason
from m4bt.ros.runtime import RosRuntime
from m4bt.ros.scans import LioScans, nearest_index
from m4bt.sim.robot import SimRobot
from m4bt.sim.world import load_world, world_from_yaml
from m4bt.types import Mode, Pose2D, ReasonCode, Twist2D

WaitFor = Callable[[Callable[[], bool], float, str | Callable[[], str]], None]
MISSIONS = Path(__file__).resolve().parent / "missions"
TIMEOUT_S = 20.0


def test_the_mount_turns_fastlio_frames_into_base_link_and_back() -> None:
    mount = lidar_mount(M4Config())
    # At start-up the sensor frame is camera_init: base_link at the map origin.
    origin = mount.base_pose(SensorPose((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)))
    assert (origin.x, origin.y, origin.yaw) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    for pose in (Pose2D(1.5, -2.0, 0.7), Pose2D(-3.0, 4.0, -3.1)):
        back = mount.base_pose(mount.sensor_pose(pose))
        assert (back.x, back.y, back.yaw) == pytest.approx((pose.x, pose.y, pose.yaw), abs=1e-9)
    points = np.random.default_rng(3).uniform(-5, 5, size=(100, 3)).astype(np.float32)
    np.testing.assert_allclose(mount.points_to_sensor(mount.points_to_base(points)), points, atol=1e-5)
    # The MID-360 looks down: the sensor's -z (upside down, tilted 30 deg forward) points below.
    down = mount.points_to_base(np.array([[0.0, 0.0, -1.0]], dtype=np.float32))[0] - mount.translation
    tilt_rad = M4Config().robot.lidar_tilt_from_inverted_vertical_rad
    assert down[2] == pytest.approx(math.cos(tilt_rad), abs=1e-6)


def test_a_scan_in_the_level_frame_keeps_map_heights_when_the_body_is_in_the_air() -> None:
    mount = lidar_mount(M4Config())
    base = Pose2D(3.0, -1.0, 0.8)
    flying = mount.base_transform(mount.sensor_pose(base, height_m=1.2))
    floor_map = np.array([[3.5, -1.0, 0.0], [2.0, 0.5, 0.0]])
    # Floor points as the sensor sees them from 1.2 m up ...
    sensor_from_map = np.linalg.inv(
        flying @ np.vstack([np.hstack([mount.rotation, mount.translation[:, None]]), [0, 0, 0, 1]])
    )
    in_sensor = (floor_map @ sensor_from_map[:3, :3].T + sensor_from_map[:3, 3]).astype(np.float32)
    level, origin = mount.level_scan(in_sensor, flying)
    # ... are at height 0 in the level frame, and the sensor 1.2 m + its mount height above it.
    np.testing.assert_allclose(level[:, 2], 0.0, atol=1e-5)
    assert origin[2] == pytest.approx(1.2 + mount.translation[2])
    c, s = math.cos(base.yaw), math.sin(base.yaw)
    expected_xy = (floor_map[:, :2] - (base.x, base.y)) @ np.array([[c, -s], [s, c]])
    np.testing.assert_allclose(level[:, :2], expected_xy, atol=1e-5)


def test_a_tilted_robot_s_scan_is_the_same_frame_in_process_and_through_fastlio_messages() -> None:
    """One stack: the simulator's in-process frame (levelled with the body's attitude) equals what
    the robot's side makes of the ROS simulator node's messages (the body-frame scan in the sensor
    frame, the LIO pose with its roll, pitch and height)."""
    config = M4Config()
    mount = lidar_mount(config)
    world = world_from_yaml(
        {
            "size_m": [6.0, 4.0],
            "start": {"x": 2.0, "y": 2.0, "yaw_rad": 0.4},
            "features": [  # a board under the left wheels: the body rolls and stands higher
                {
                    "type": "plank",
                    "x": 2.0,
                    "y": 2.25,
                    "yaw_rad": 0.4,
                    "length_m": 2.0,
                    "width_m": 0.3,
                    "thickness_m": 0.06,
                }
            ],
        },
        "tilted",
        config,
    )
    scans = []
    for _ in range(2):
        robot = SimRobot(world, ManualClock(), config)
        robot.step(0.2)
        scans.append(robot)
    in_process = scans[0].point_cloud()
    body = scans[1].body_point_cloud()
    assert in_process is not None and body is not None
    frame, attitude = body
    assert abs(attitude.roll_rad) > 0.02 and attitude.z_m > 0.01
    sensor = mount.sensor_pose(frame.pose, attitude.z_m, attitude.roll_rad, attitude.pitch_rad)
    lio = LioScans(mount, config.ros, DropCounter("test", ManualClock(), 1.0))
    msg = Odometry()
    msg.header.stamp = _stamp(frame.stamp_s)
    position, orientation = msg.pose.pose.position, msg.pose.pose.orientation
    position.x, position.y, position.z = sensor.position
    orientation.x, orientation.y, orientation.z, orientation.w = sensor.orientation
    lio.add_lio(msg)
    lio.add_cloud(xyz_to_pointcloud2(mount.points_to_sensor(frame.points), "body", _stamp(frame.stamp_s)))
    over_ros = lio.take()
    assert over_ros is not None
    np.testing.assert_allclose(over_ros.points, in_process.points, atol=2e-4)
    assert over_ros.sensor_origin == pytest.approx(in_process.sensor_origin, abs=1e-5)
    assert over_ros.ground_z_m == pytest.approx(in_process.ground_z_m, abs=1e-6)
    assert (over_ros.pose.x, over_ros.pose.y, over_ros.pose.yaw) == pytest.approx(
        (in_process.pose.x, in_process.pose.y, in_process.pose.yaw), abs=1e-6
    )


def test_a_mount_that_is_not_a_rotation_is_refused() -> None:
    with pytest.raises(ValueError, match="3 x 3 rotation matrix"):
        LidarMount(np.diag([1.0, 1.0, -1.0]), (0.0, 0.0, 0.3))
    with pytest.raises(ValueError, match="three finite numbers"):
        LidarMount(np.eye(3), (0.0, math.nan, 0.3))


def test_a_scan_takes_the_lio_pose_nearest_its_stamp() -> None:
    poses = [(1.0, Pose2D(1, 0, 0)), (1.1, Pose2D(2, 0, 0)), (1.2, Pose2D(3, 0, 0))]
    assert nearest_index(poses, 1.09, 0.05) == 1
    assert nearest_index(poses, 1.3, 0.05) is None and nearest_index([], 1.0, 0.05) is None


def test_the_path_message_faces_along_the_path() -> None:
    msg = path_message(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]), "map", 5.0)
    assert msg.header.frame_id == "map" and len(msg.poses) == 3
    yaws = [2 * math.atan2(p.pose.orientation.z, p.pose.orientation.w) for p in msg.poses]
    assert yaws == pytest.approx([0.0, math.pi / 2, math.pi / 2])


def test_the_robot_over_topics_reads_lio_wheels_and_scans_and_drops_bad_messages(wait_for: WaitFor) -> None:
    config = M4Config()
    mount = lidar_mount(config)
    with RosRuntime("test_robot_side") as robot_side, RosRuntime("test_sensor_side") as sensors:
        clock = RosClock(robot_side.node.get_clock())
        robot = RosRobot(
            robot_side,
            config,
            clock,
            mount,
            RobotCommandClient(robot_side.node, config.ros),
            receive_clouds=True,
        )
        assert not robot.pose().is_finite() and math.isnan(robot.velocity().v_mps)
        lio = sensors.node.create_publisher(Odometry, topics.LIO_ODOMETRY, state_qos(config.ros))
        wheels = sensors.node.create_publisher(Odometry, topics.ODOM, state_qos(config.ros))
        clouds = sensors.node.create_publisher(PointCloud2, topics.CLOUD, state_qos(config.ros))
        wait_for(
            lambda: min(p.get_subscription_count() for p in (lio, wheels, clouds)) > 0, TIMEOUT_S, "the robot"
        )
        stamp = clock.now()
        base = Pose2D(2.0, 3.0, 0.5)
        points_base = np.array([[1.0, 0.0, 0.0], [2.0, 1.0, 0.1]], dtype=np.float32)
        # The scan comes first; it waits for the LIO pose of its stamp.
        clouds.publish(xyz_to_pointcloud2(mount.points_to_sensor(points_base), "body", _stamp(stamp)))
        lio.publish(_lio_message(mount, base, stamp))
        wheels.publish(odometry_from_2d(Odometry2D(base, Twist2D(0.2, 0.0), stamp, "odom", "base_link")))
        bad = _lio_message(mount, base, stamp + 0.1)
        bad.pose.pose.orientation.w = math.nan
        lio.publish(bad)
        wait_for(lambda: robot.drops.count(DropReason.NONFINITE_POSE) == 1, TIMEOUT_S, "the NaN pose dropped")
        frame = robot.point_cloud()
        assert frame is not None and robot.point_cloud() is None
        np.testing.assert_allclose(frame.points, points_base, atol=1e-5)
        assert frame.sensor_origin == pytest.approx(mount.sensor_origin, abs=1e-9)
        assert frame.stamp_s == pytest.approx(stamp, abs=1e-6)
        assert (frame.pose.x, frame.pose.y, frame.pose.yaw) == pytest.approx((2.0, 3.0, 0.5), abs=1e-9)
        assert robot.pose() == frame.pose and math.isfinite(robot.velocity().v_mps)


def _stamp(seconds: float) -> object:
    from m4bt.ros.conversions import seconds_to_stamp

    return seconds_to_stamp(seconds)


def _lio_message(mount: LidarMount, base: Pose2D, stamp_s: float) -> Odometry:
    sensor = mount.sensor_pose(base)
    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = "camera_init", "body"
    msg.header.stamp = _stamp(stamp_s)
    position, orientation = msg.pose.pose.position, msg.pose.pose.orientation
    position.x, position.y, position.z = sensor.position
    orientation.x, orientation.y, orientation.z, orientation.w = sensor.orientation
    return msg


def test_transforms_and_flights_go_to_the_robot_and_malformed_requests_are_counted(wait_for: WaitFor) -> None:
    config = M4Config()
    sim_clock = ManualClock()
    sim = SimRobot(load_world(MISSIONS / "system_world.yaml", config), sim_clock, config)
    with RosRuntime("test_executive_side") as executive, RosRuntime("test_robot_server") as robot_side:
        impatient_config = replace(config.ros, robot_discovery_timeout_s=0.3)
        impatient = RobotCommandClient(executive.node, impatient_config)
        refused = impatient.transform(Mode.AERIAL)
        assert not refused.done()  # it waits for a robot to appear
        wait_for(refused.done, TIMEOUT_S, "the request with nobody serving it to fail")
        assert refused.result() is False
        # A request made before the robot's node is discovered waits for it and is carried out.
        client = RobotCommandClient(executive.node, config.ros)
        transform = client.transform(Mode.AERIAL)
        server = RobotCommandServer(robot_side.node, config.ros, sim)
        junk = executive.node.create_publisher(String, topics.ROBOT_COMMAND, state_qos(config.ros))
        wait_for(lambda: junk.get_subscription_count() > 0, TIMEOUT_S, "the robot's command subscription")
        junk.publish(String(data='{"id": 99, "action": "dance"}'))
        junk.publish(String(data="not json"))
        wait_for(lambda: server.malformed_commands == 2, TIMEOUT_S, "the malformed commands counted")
        # The robot's side steps the simulation (12x real time) and answers, in its own thread.
        robot_side.node.create_timer(0.02, lambda: (sim.step(0.25), server.poll()))
        wait_for(transform.done, TIMEOUT_S, "the transform")
        assert transform.result(timeout=0) is True and client.mode() is Mode.AERIAL
        flight = client.fly_to(50.0, 50.0)  # outside the world: the robot refuses
        wait_for(flight.done, TIMEOUT_S, "the refused flight")
        assert failure_reason(flight) is ReasonCode.FLIGHT_REFUSED and client.malformed_feedback == 0


def test_goals_in_another_frame_or_not_finite_are_dropped_and_a_good_goal_is_taken(wait_for: WaitFor) -> None:
    backend = RosBackend(load_mission(MISSIONS / "ros_executive.yaml"))
    try:
        node = ExecutiveNode(backend)
        with RosRuntime("test_goal_sender") as sender:
            goals = sender.node.create_publisher(PoseStamped, topics.GOAL_POSE, state_qos(backend.config.ros))
            backend.spin_for(TIMEOUT_S, until=lambda: goals.get_subscription_count() > 0)
            stamp = sender.node.get_clock().now().to_msg()
            goals.publish(pose2d_to_pose_stamped(Pose2D(1.0, 1.0, 0.0), "odom", stamp))
            goals.publish(pose2d_to_pose_stamped(Pose2D(math.inf, 1.0, 0.0), "map", stamp))
            goals.publish(pose2d_to_pose_stamped(Pose2D(4.0, 5.0, 0.0), "map", stamp))
            backend.spin_for(TIMEOUT_S, until=lambda: node.pending_goals is not None)
        assert node.pending_goals == ((4.0, 5.0),)
        assert node.goal_drops.count(DropReason.GOAL_FRAME) == 1
        assert node.goal_drops.count(DropReason.NONFINITE_POSE) == 1
    finally:
        backend.close()


def test_the_executive_refuses_a_bad_mission_and_a_bad_parameter(tmp_path: Path) -> None:
    def run(*arguments: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "m4bt", "ros", "executive", *arguments],
            env=child_environment(),
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )

    missing = run("--mission", str(tmp_path / "none.yaml"))
    assert missing.returncode == 2 and "none.yaml" in missing.stderr
    mission = str(MISSIONS / "ros_executive.yaml")
    bad = run("--mission", mission, "--ros-args", "-p", "ros.executive_perception:=telepathy")
    expected = "'ros.executive_perception': expected one of 'remote', 'in_process', found 'telepathy'"
    assert bad.returncode == 2 and expected in bad.stderr
