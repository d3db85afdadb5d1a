"""Skid-steer kinematics, saturation, deadband, command timeout and wheel odometry (no I/O)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from m4bt.config import DriveConfig, RobotConfig
from m4bt.hardware.kinematics import (
    CommandGate,
    DifferentialKinematics,
    DriveLogic,
    WheelOdometry,
    WheelSpeeds,
    int32_delta,
    to_int32,
)
from m4bt.types import Pose2D, Twist2D

DRIVE = DriveConfig()
ROBOT = RobotConfig()
KIN = DifferentialKinematics(DRIVE, ROBOT)
RPM_PER_MPS = 60.0 / (2 * math.pi * 0.076)
PULSES_PER_M = 4096 / (2 * math.pi * 0.076)


def test_inverse_uses_the_thesis_formulae() -> None:
    wheels = KIN.inverse(0.2, 0.5)
    assert wheels.left_rpm == pytest.approx((0.2 - 0.5 * 0.47 / 2) * RPM_PER_MPS)
    assert wheels.right_rpm == pytest.approx((0.2 + 0.5 * 0.47 / 2) * RPM_PER_MPS)


@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0))
def test_forward_inverts_inverse(v: float, w: float) -> None:
    twist = KIN.forward(KIN.inverse(v, w))
    assert twist.v_mps == pytest.approx(v, abs=1e-12)
    assert twist.w_rad_s == pytest.approx(w, abs=1e-12)


def test_command_limits_clamp_and_refuse_non_finite() -> None:
    assert KIN.clamp_command(Twist2D(2.5, -3.0)) == Twist2D(1.0, -1.0)
    with pytest.raises(ValueError, match="non-finite"):
        KIN.clamp_command(Twist2D(math.nan, 0.0))
    with pytest.raises(ValueError, match="non-finite"):
        KIN.wheel_command(Twist2D(0.1, math.inf), 30.0)


@given(st.floats(0.05, 1.0), st.floats(-1.0, 1.0))
def test_saturation_keeps_curvature_and_respects_the_limit(v: float, w: float) -> None:
    raw = KIN.inverse(v, w)
    saturated = KIN.saturate(raw, 29.3)
    assert saturated.max_abs_rpm() <= 29.3 + 1e-9
    commanded = KIN.forward(raw)
    driven = KIN.forward(saturated)
    assert driven.w_rad_s / driven.v_mps == pytest.approx(commanded.w_rad_s / commanded.v_mps, rel=1e-9)


def test_clipping_each_wheel_alone_would_straighten_the_turn() -> None:
    raw = KIN.inverse(1.0, 1.0)  # 96 and 155 rev/min, both above the motor's 29.3
    clipped = WheelSpeeds(min(raw.left_rpm, 29.3), min(raw.right_rpm, 29.3))
    saturated = KIN.saturate(raw, 29.3)
    curvature = lambda wheels: KIN.forward(wheels).w_rad_s / KIN.forward(wheels).v_mps  # noqa: E731
    assert curvature(saturated) == pytest.approx(1.0)
    assert curvature(clipped) == pytest.approx(0.0)


def test_deadband_zeroes_slow_wheels_only() -> None:
    assert KIN.apply_deadband(WheelSpeeds(0.99, -0.5)) == WheelSpeeds(0.0, 0.0)
    assert KIN.apply_deadband(WheelSpeeds(1.0, -2.0)) == WheelSpeeds(1.0, -2.0)
    assert KIN.wheel_command(Twist2D(0.003, 0.0), 30.0) == WheelSpeeds(0.0, 0.0)


def test_velocity_units_carry_the_mirrored_left_side_and_the_register_limit() -> None:
    forward = KIN.to_velocity_units(KIN.inverse(0.1, 0.0))
    expected = round(0.1 * RPM_PER_MPS / 0.229)
    assert forward == (-expected, expected, -expected, expected)
    assert KIN.to_velocity_units(WheelSpeeds(100.0, -100.0), limit_units=128) == (-128, -128, -128, -128)
    assert KIN.from_velocity_units(forward).left_rpm == pytest.approx(expected * 0.229)


def test_command_gate_times_out_after_300_ms_and_refuses_bad_commands() -> None:
    gate = CommandGate(0.3)
    assert gate.active(0.0) is None
    assert gate.submit(Twist2D(0.2, 0.0), stamp_s=1.0, now_s=1.0)
    assert gate.active(1.299) == Twist2D(0.2, 0.0)
    assert gate.active(1.301) is None
    assert not gate.submit(Twist2D(0.1, 0.0), stamp_s=0.5, now_s=1.4)
    assert not gate.submit(Twist2D(0.1, 0.0), stamp_s=5.0, now_s=1.4)
    assert not gate.submit(Twist2D(math.nan, 0.0), stamp_s=1.4, now_s=1.4)
    assert gate.rejected == {"out_of_order": 1, "future_stamp": 1, "non_finite": 1}
    assert gate.expiry_s() == pytest.approx(1.3)


def test_drive_logic_saturates_at_the_lower_limit_and_stops_when_stale() -> None:
    logic = DriveLogic(DRIVE, ROBOT)
    logic.set_max_rpm(128 * 0.229)
    logic.submit(Twist2D(1.0, 0.0), 0.0, 0.0)
    assert logic.wheel_speeds(0.1) == WheelSpeeds(pytest.approx(29.312), pytest.approx(29.312))
    logic.set_max_rpm(100.0)  # above motor_max_rpm: the motor's own limit stays in force
    assert logic.max_rpm == 30.0
    assert logic.wheel_speeds(0.31) == WheelSpeeds(0.0, 0.0)


def test_int32_counters_wrap() -> None:
    assert to_int32(0xFFFFFFFF) == -1
    assert int32_delta(to_int32(0x80000005), 0x7FFFFFFB) == 10


def _drive_straight(odometry: WheelOdometry, start: int, metres: float, steps: int) -> None:
    pulses = metres * PULSES_PER_M
    for k in range(1, steps + 1):
        step = round(pulses * k / steps)
        # Left servos are mirrored: forward is negative for them. SDK values are unsigned.
        positions = [(start - step) & 0xFFFFFFFF, start + step, (start - step) & 0xFFFFFFFF, start + step]
        odometry.update(positions, [0, 0, 0, 0], stamp_s=0.02 * k)


def test_straight_line_across_the_int32_wrap() -> None:
    odometry = WheelOdometry(DRIVE, ROBOT)
    odometry.update([-(2**31) + 100, 2**31 - 100, -(2**31) + 100, 2**31 - 100], [0] * 4, stamp_s=0.0)
    pulses = PULSES_PER_M
    for k in range(1, 201):  # 1 m in 4 s
        step = round(pulses * k / 200)
        positions = [
            to_int32(-(2**31) + 100 - step),
            to_int32(2**31 - 100 + step),
            to_int32(-(2**31) + 100 - step),
            to_int32(2**31 - 100 + step),
        ]
        estimate = odometry.update(positions, [-100, 100, -100, 100], stamp_s=0.02 * k)
    assert estimate is not None
    assert estimate.pose.x == pytest.approx(1.0, abs=1e-3)
    assert estimate.pose.y == pytest.approx(0.0, abs=1e-9)
    assert estimate.twist.v_mps == pytest.approx(KIN.rpm_to_mps(100 * 0.229))
    assert estimate.distance_m == pytest.approx(1.0, abs=1e-3)
    assert not odometry.dropped


def test_turn_in_place_and_covariance_growth() -> None:
    odometry = WheelOdometry(DRIVE, ROBOT)
    arc = math.pi * 0.47  # each side travels half the circle of diameter L -> a full turn
    side = arc * PULSES_PER_M
    odometry.update([0, 0, 0, 0], [0] * 4, 0.0)
    for k in range(1, 201):
        step = round(side * k / 200)
        estimate = odometry.update([step, step, step, step], [0] * 4, 0.02 * k)  # left back, right fwd
    assert estimate is not None
    assert abs(math.sin(estimate.pose.yaw)) < 1e-3 and math.cos(estimate.pose.yaw) > 0.999
    assert math.hypot(estimate.pose.x, estimate.pose.y) < 1e-6
    covariance = estimate.pose_covariance
    assert np.allclose(covariance, covariance.T)
    assert np.all(np.linalg.eigvalsh(covariance) >= -1e-15)
    assert covariance[2, 2] > 0


def test_encoder_discontinuity_and_stale_stamps_are_dropped_and_counted() -> None:
    odometry = WheelOdometry(DRIVE, ROBOT)
    _drive_straight(odometry, start=10_000_000, metres=0.5, steps=100)
    before = odometry.estimate()
    assert before is not None
    # A reboot re-bases Present Position within one turn: a jump of millions of pulses.
    odometry.update([1000, 2000, 3000, 4000], [0] * 4, stamp_s=2.02)
    odometry.update([1000, 2000, 3000, 4000], [0] * 4, stamp_s=2.02)
    assert odometry.dropped == {"encoder_discontinuity": 1, "stamp_not_increasing": 1}
    after = odometry.estimate()
    assert after is not None and after.pose == before.pose
    odometry.update([1000 - 86, 2000 + 86, 3000 - 86, 4000 + 86], [0] * 4, stamp_s=2.06)
    resumed = odometry.estimate()
    assert resumed is not None and resumed.pose.x == pytest.approx(before.pose.x + 86 / PULSES_PER_M)


def test_integrate_accepts_side_distances_for_a_simulated_robot() -> None:
    odometry = WheelOdometry(DRIVE, ROBOT, start=Pose2D(1.0, 2.0, math.pi / 2))
    estimate = odometry.integrate(0.1, 0.1, WheelSpeeds(10.0, 10.0), stamp_s=0.1)
    assert estimate.pose.x == pytest.approx(1.0) and estimate.pose.y == pytest.approx(2.1)
    with pytest.raises(ValueError, match="non-finite"):
        odometry.reset(Pose2D(math.nan, 0.0, 0.0))
