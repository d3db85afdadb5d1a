"""Simulated localisation: the FAST-LIO stand-in and the wheel encoders."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from m4bt.clock import ManualClock
from m4bt.config import DriveConfig, M4Config, RobotConfig, SimConfig
from m4bt.hardware.kinematics import DifferentialKinematics, WheelOdometry
from m4bt.sim.localization import SimulatedEncoders, SimulatedLio
from m4bt.sim.robot import SimRobot
from m4bt.sim.terrain import Box
from m4bt.sim.world import WorldSpec, build_world
from m4bt.types import Pose2D, Twist2D


def test_lio_at_rest_has_the_configured_white_noise_and_no_drift() -> None:
    config = SimConfig()
    lio = SimulatedLio(config, np.random.default_rng(0))
    truth = Pose2D(2.0, -1.0, 0.5)
    poses = np.array([[p.x, p.y, p.yaw] for p in (lio.measure(truth, 0.1 * k).pose for k in range(4000))])
    assert poses.mean(axis=0) == pytest.approx([2.0, -1.0, 0.5], abs=1e-3)
    assert poses[:, 0].std() == pytest.approx(config.lio_position_noise_m, rel=0.05)
    assert poses[:, 2].std() == pytest.approx(config.lio_yaw_noise_rad, rel=0.05)
    assert lio.drift == (0.0, 0.0, 0.0)
    sample = lio.measure(truth, 400.0)
    assert sample.stamp_s == 400.0
    assert np.diag(sample.covariance) == pytest.approx(
        [config.lio_position_noise_m**2, config.lio_position_noise_m**2, config.lio_yaw_noise_rad**2]
    )


def test_lio_drift_spreads_with_the_square_root_of_distance() -> None:
    config = dataclasses.replace(SimConfig(), lio_position_noise_m=0.0, lio_yaw_noise_rad=0.0)
    finals = []
    for seed in range(300):
        lio = SimulatedLio(config, np.random.default_rng(seed))
        for k in range(101):  # 10 m in 10 cm steps
            pose = lio.measure(Pose2D(0.1 * k, 0.0, 0.0), 0.1 * k).pose
        finals.append((pose.x - 10.0, pose.y, pose.yaw))
    spread = np.array(finals).std(axis=0)
    expected = math.sqrt(10.0)
    assert spread[0] == pytest.approx(config.lio_drift_m_per_sqrt_m * expected, rel=0.15)
    assert spread[1] == pytest.approx(config.lio_drift_m_per_sqrt_m * expected, rel=0.15)
    assert spread[2] == pytest.approx(config.lio_yaw_drift_rad_per_sqrt_m * expected, rel=0.15)


def test_encoders_read_like_the_servos_and_integrate_back_to_the_arc() -> None:
    drive, robot = DriveConfig(), RobotConfig()
    kinematics = DifferentialKinematics(drive, robot)
    encoders = SimulatedEncoders(drive, robot)
    odometry = WheelOdometry(drive, robot)
    odometry.update(encoders.positions_pulse(), encoders.velocities_units(), 0.0)
    v, w, dt = 0.2, 0.3, 0.02
    left, right = v - w * robot.track_width_m / 2, v + w * robot.track_width_m / 2
    for k in range(1, 501):  # 10 s on an arc
        encoders.advance(left * dt, right * dt, left, right)
        estimate = odometry.update(encoders.positions_pulse(), encoders.velocities_units(), k * dt)
    assert estimate is not None and not odometry.dropped
    radius, angle = v / w, w * 10.0
    assert estimate.pose.x == pytest.approx(radius * math.sin(angle), abs=2e-3)
    assert estimate.pose.y == pytest.approx(radius * (1 - math.cos(angle)), abs=2e-3)
    assert estimate.pose.yaw == pytest.approx(angle, abs=2e-3)
    assert estimate.twist.v_mps == pytest.approx(v, abs=2e-3)
    # Forward is clockwise for the mirrored left servos: their counters run down.
    positions = encoders.positions_pulse()
    assert positions[0] < 0 < positions[1] and positions[2] < 0 < positions[3]
    assert encoders.velocities_units()[1] == round(kinematics.mps_to_rpm(right) / drive.velocity_unit_rpm)


def test_the_robot_publishes_lio_at_its_rate_and_wheel_odometry_every_drive_cycle() -> None:
    world = build_world(WorldSpec(size_m=(6.0, 4.0), start=Pose2D(1.0, 2.0, 0.0)))
    config = M4Config()
    clock = ManualClock()
    robot = SimRobot(world, clock, config)
    stamps = []
    for _ in range(20):
        robot.send_velocity(Twist2D(0.2, 0.0))
        robot.step(1.0 / config.drive.loop_rate_hz)
        lio = robot.lio_pose()
        assert lio is not None
        stamps.append(lio.stamp_s)
        odometry = robot.wheel_odometry()
        assert odometry is not None and odometry.stamp_s == pytest.approx(clock.now())
    assert sorted(set(stamps)) == pytest.approx([k / config.sim.lio_rate_hz for k in range(5)])
    counts = robot.estimate().counts
    assert counts.wheel_fused == 21 and counts.lio_fused == 5  # the first of each at the start


def test_slip_against_a_step_shows_as_odometry_error_not_lio_error() -> None:
    world = build_world(
        WorldSpec(size_m=(6.0, 4.0), features=(Box(3.0, 2.0, 0.4, 3.0, 0.3),), start=Pose2D(1.0, 2.0, 0.0))
    )
    robot = SimRobot(world, ManualClock())
    for _ in range(120):
        robot.send_velocity(Twist2D(0.3, 0.0))
        robot.step(0.1)
    truth, lio, odometry = robot.truth(), robot.lio_pose(), robot.wheel_odometry()
    assert lio is not None and odometry is not None
    assert odometry.pose.x - truth.x > 1.0
    assert abs(lio.pose.x - truth.x) < 0.05
    assert robot.pose().distance_to(truth.x, truth.y) < 0.05
