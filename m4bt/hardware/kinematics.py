"""Skid-steer kinematics and drive rules of M4's ground mode, with no I/O.

Everything here is a pure function of :class:`~m4bt.config.DriveConfig` and of the values
passed in, so that the Dynamixel drive (:mod:`m4bt.hardware.drive`) and the simulated robot
obey the same rules: command limits, the motors' speed limit applied with the turning
curvature kept, the RPM deadband, the command timeout, and wheel odometry with midpoint
integration over the encoders' multi-turn Present Position.

Sign conventions: a wheel speed is positive when it drives the robot forward. Servo
registers are in the servo's own sense (positive = counter-clockwise seen from the horn);
``DriveConfig.motor_directions`` maps one to the other, motor by motor, in the order
front-left, front-right, back-left, back-right.
"""

from __future__ import annotations

import math
import threading
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from m4bt.config import DriveConfig, RobotConfig
from m4bt.types import ZERO_TWIST, Pose2D, Twist2D

MOTOR_NAMES = ("front-left", "front-right", "back-left", "back-right")
"""Names of the four wheel servos in ``DriveConfig.motor_ids`` order."""
LEFT_MOTORS = (0, 2)
RIGHT_MOTORS = (1, 3)

_INT32_SPAN = 1 << 32
_INT32_HALF = 1 << 31


def to_int32(value: int) -> int:
    """Read a 32-bit register value (as the SDK returns it, unsigned) as two's complement."""
    value &= _INT32_SPAN - 1
    return value - _INT32_SPAN if value >= _INT32_HALF else value


def int32_delta(new: int, old: int) -> int:
    """Signed difference ``new - old`` of two 32-bit counters, across the int32 wrap-around."""
    return ((new - old + _INT32_HALF) % _INT32_SPAN) - _INT32_HALF


def wrap_angle(angle_rad: float) -> float:
    """``angle_rad`` mapped into [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class WheelSpeeds:
    """Speeds of the left and right wheel pairs in rev/min; positive drives the robot forward."""

    left_rpm: float
    right_rpm: float

    def max_abs_rpm(self) -> float:
        """The larger of the two magnitudes, rev/min."""
        return max(abs(self.left_rpm), abs(self.right_rpm))


ZERO_WHEELS = WheelSpeeds(0.0, 0.0)


class DifferentialKinematics:
    """Inverse and forward kinematics of the skid-steer drive, and the unit conversions."""

    def __init__(self, drive: DriveConfig, robot: RobotConfig) -> None:
        self._drive = drive
        self._robot = robot
        self._metres_per_rev = 2.0 * math.pi * robot.wheel_radius_m * drive.gear_ratio

    @property
    def drive(self) -> DriveConfig:
        return self._drive

    @property
    def robot(self) -> RobotConfig:
        return self._robot

    def mps_to_rpm(self, speed_mps: float) -> float:
        """Servo rev/min for a wheel ground speed: RPM = 60 v / (2 pi r G)."""
        return 60.0 * speed_mps / self._metres_per_rev

    def rpm_to_mps(self, rpm: float) -> float:
        """Wheel ground speed in m/s for a servo speed in rev/min."""
        return rpm * self._metres_per_rev / 60.0

    def pulses_to_m(self, pulses: float) -> float:
        """Ground distance in metres for an encoder step in Present Position pulses."""
        return pulses / self._drive.encoder_pulses_per_rev * self._metres_per_rev

    def rpm_limit_of_register(self, velocity_limit_units: int) -> float:
        """The Velocity Limit register value in rev/min."""
        return velocity_limit_units * self._drive.velocity_unit_rpm

    def clamp_command(self, twist: Twist2D) -> Twist2D:
        """The command limited to +-max_speed_mps and +-max_yaw_rate_rad_s.

        Raises ``ValueError`` on a NaN or infinite component: such a command is refused, never
        clamped into a plausible one.
        """
        if not (math.isfinite(twist.v_mps) and math.isfinite(twist.w_rad_s)):
            raise ValueError(f"non-finite velocity command {twist}")
        v = min(max(twist.v_mps, -self._drive.max_speed_mps), self._drive.max_speed_mps)
        w = min(max(twist.w_rad_s, -self._drive.max_yaw_rate_rad_s), self._drive.max_yaw_rate_rad_s)
        return Twist2D(v, w)

    def inverse(self, v_mps: float, w_rad_s: float) -> WheelSpeeds:
        """Wheel speeds for a body twist, no limits: v_L,R = v -+ w L / 2."""
        half_track = 0.5 * self._robot.track_width_m
        return WheelSpeeds(
            self.mps_to_rpm(v_mps - w_rad_s * half_track), self.mps_to_rpm(v_mps + w_rad_s * half_track)
        )

    def forward(self, wheels: WheelSpeeds) -> Twist2D:
        """Body twist for wheel speeds: v = (v_L + v_R) / 2, w = (v_R - v_L) / L."""
        left, right = self.rpm_to_mps(wheels.left_rpm), self.rpm_to_mps(wheels.right_rpm)
        return Twist2D(0.5 * (left + right), (right - left) / self._robot.track_width_m)

    @staticmethod
    def saturate(wheels: WheelSpeeds, max_rpm: float) -> WheelSpeeds:
        """Scale both sides by one factor so that neither exceeds ``max_rpm``.

        The ratio v_R / v_L, hence the turning curvature w / v, is kept: the robot drives the
        commanded arc more slowly instead of a different path (clipping each side alone would
        straighten turns).
        """
        if not max_rpm > 0:
            raise ValueError(f"max_rpm must be positive, found {max_rpm}")
        largest = wheels.max_abs_rpm()
        if largest <= max_rpm:
            return wheels
        scale = max_rpm / largest
        return WheelSpeeds(wheels.left_rpm * scale, wheels.right_rpm * scale)

    def apply_deadband(self, wheels: WheelSpeeds) -> WheelSpeeds:
        """Each side below ``rpm_deadband`` in magnitude becomes exactly zero (no creeping)."""
        deadband = self._drive.rpm_deadband
        return WheelSpeeds(
            0.0 if abs(wheels.left_rpm) < deadband else wheels.left_rpm,
            0.0 if abs(wheels.right_rpm) < deadband else wheels.right_rpm,
        )

    def wheel_command(self, twist: Twist2D, max_rpm: float) -> WheelSpeeds:
        """Command limits, inverse kinematics, curvature-keeping saturation, deadband."""
        limited = self.clamp_command(twist)
        wheels = self.saturate(self.inverse(limited.v_mps, limited.w_rad_s), max_rpm)
        return self.apply_deadband(wheels)

    def to_velocity_units(
        self, wheels: WheelSpeeds, limit_units: int | None = None
    ) -> tuple[int, int, int, int]:
        """Goal Velocity register values of the four servos (motor_ids order), direction signs applied.

        Values are rounded to the nearest unit and, when ``limit_units`` (the Velocity Limit
        register) is given, clipped to it, so that a servo never rejects the write.
        """
        side_rpm = (wheels.left_rpm, wheels.right_rpm, wheels.left_rpm, wheels.right_rpm)
        units = []
        for rpm, sign in zip(side_rpm, self._drive.motor_directions, strict=True):
            value = round(sign * rpm / self._drive.velocity_unit_rpm)
            if limit_units is not None:
                value = min(max(value, -limit_units), limit_units)
            units.append(int(value))
        return (units[0], units[1], units[2], units[3])

    def from_velocity_units(self, units: Sequence[int]) -> WheelSpeeds:
        """Wheel speeds from the four Present Velocity values (signed units, motor_ids order)."""
        rpm = [
            sign * value * self._drive.velocity_unit_rpm
            for value, sign in zip(units, self._drive.motor_directions, strict=True)
        ]
        return WheelSpeeds(
            0.5 * (rpm[LEFT_MOTORS[0]] + rpm[LEFT_MOTORS[1]]),
            0.5 * (rpm[RIGHT_MOTORS[0]] + rpm[RIGHT_MOTORS[1]]),
        )


class CommandGate:
    """Holds the newest velocity command; a command older than the timeout counts as none.

    Thread-safe: commands come from one thread (ROS callback, stdin) while the drive loop reads
    from another. Refused commands are counted by reason in :attr:`rejected`.
    """

    def __init__(self, timeout_s: float) -> None:
        if not timeout_s > 0:
            raise ValueError(f"command timeout must be positive, found {timeout_s}")
        self._timeout_s = timeout_s
        self._lock = threading.Lock()
        self._twist: Twist2D | None = None
        self._stamp_s = -math.inf
        self.rejected: Counter[str] = Counter()

    def submit(self, twist: Twist2D, stamp_s: float, now_s: float) -> bool:
        """Take ``twist`` issued at ``stamp_s`` (same clock as ``now_s``); False when refused.

        Refused: non-finite values, a stamp in the future (it would outlive the timeout), and
        a stamp older than the newest command already held (out of order).
        """
        with self._lock:
            if not (math.isfinite(twist.v_mps) and math.isfinite(twist.w_rad_s) and math.isfinite(stamp_s)):
                self.rejected["non_finite"] += 1
                return False
            if stamp_s > now_s:
                self.rejected["future_stamp"] += 1
                return False
            if stamp_s < self._stamp_s:
                self.rejected["out_of_order"] += 1
                return False
            self._twist, self._stamp_s = twist, stamp_s
            return True

    def active(self, now_s: float) -> Twist2D | None:
        """The newest command if it is at most ``timeout_s`` old at ``now_s``, else None."""
        with self._lock:
            if self._twist is None or now_s - self._stamp_s > self._timeout_s:
                return None
            return self._twist

    def expiry_s(self) -> float | None:
        """Clock time at which the newest command times out (None when there is none)."""
        with self._lock:
            return None if self._twist is None else self._stamp_s + self._timeout_s

    def last_stamp_s(self) -> float | None:
        """Stamp of the newest accepted command (None when there is none)."""
        with self._lock:
            return None if self._twist is None else self._stamp_s

    def clear(self) -> None:
        """Forget the held command: the wheels stay still until a newer command arrives."""
        with self._lock:
            self._twist = None


class DriveLogic:
    """Command in, wheel speeds out: the rules that every M4 ground drive obeys, real or simulated.

    ``max_rpm`` is the motors' limit: ``DriveConfig.motor_max_rpm`` until :meth:`set_max_rpm`
    lowers it (the real drive does so with the Velocity Limit register read at start-up).
    """

    def __init__(self, drive: DriveConfig, robot: RobotConfig) -> None:
        self.kinematics = DifferentialKinematics(drive, robot)
        self.gate = CommandGate(drive.command_timeout_s)
        self._max_rpm = drive.motor_max_rpm

    @property
    def max_rpm(self) -> float:
        return self._max_rpm

    def set_max_rpm(self, max_rpm: float) -> None:
        """Saturate at ``min(motor_max_rpm, max_rpm)`` from now on."""
        if not max_rpm > 0:
            raise ValueError(f"max_rpm must be positive, found {max_rpm}")
        self._max_rpm = min(self.kinematics.drive.motor_max_rpm, max_rpm)

    def submit(self, twist: Twist2D, stamp_s: float, now_s: float) -> bool:
        """Offer a command (see :meth:`CommandGate.submit`)."""
        return self.gate.submit(twist, stamp_s, now_s)

    def command(self, now_s: float) -> Twist2D:
        """The command in force at ``now_s``: the newest one, or zero once it has timed out."""
        return self.gate.active(now_s) or ZERO_TWIST

    def wheel_speeds(self, now_s: float) -> WheelSpeeds:
        """Wheel speeds to drive at ``now_s`` (zero without a fresh command)."""
        twist = self.gate.active(now_s)
        if twist is None:
            return ZERO_WHEELS
        return self.kinematics.wheel_command(twist, self._max_rpm)


@dataclass(frozen=True)
class OdometryEstimate:
    """Wheel odometry at ``stamp_s``: pose in the odom frame, body twist, and their covariances.

    ``pose_covariance`` is 3 x 3 over (x, y, yaw) in m^2, m rad, rad^2; ``twist_covariance``
    2 x 2 over (v, w). ``wheels`` are the measured wheel speeds (what a spin detector compares
    with the body's estimated speed); ``distance_m`` is the path length driven so far.
    """

    stamp_s: float
    pose: Pose2D
    twist: Twist2D
    pose_covariance: npt.NDArray[np.float64]
    twist_covariance: npt.NDArray[np.float64]
    wheels: WheelSpeeds
    distance_m: float


class WheelOdometry:
    """Dead reckoning from wheel travel: ds = (s_L + s_R) / 2, dtheta = (s_R - s_L) / L, midpoint rule.

    :meth:`update` takes the four servos' raw Present Position and Present Velocity; the
    multi-turn position counters are differenced across the int32 wrap-around, and a step that
    implies an impossible wheel speed (a servo reboot re-bases its position within one turn)
    is dropped and counted in :attr:`dropped` instead of being integrated.
    :meth:`integrate` takes side distances directly (for a simulated robot).
    """

    def __init__(self, drive: DriveConfig, robot: RobotConfig, start: Pose2D | None = None) -> None:
        self.kinematics = DifferentialKinematics(drive, robot)
        self._drive = drive
        self.dropped: Counter[str] = Counter()
        self.reset(start or Pose2D(0.0, 0.0, 0.0))

    def reset(self, pose: Pose2D) -> None:
        """Restart at ``pose`` with zero covariance; the next encoder sample is a new baseline."""
        if not pose.is_finite():
            raise ValueError(f"odometry cannot start at a non-finite pose {pose}")
        self._x, self._y, self._yaw = pose.x, pose.y, wrap_angle(pose.yaw)
        self._covariance = np.zeros((3, 3))
        self._distance_m = 0.0
        self._last_positions: tuple[int, ...] | None = None
        self._last_stamp_s: float | None = None
        self._estimate: OdometryEstimate | None = None

    def estimate(self) -> OdometryEstimate | None:
        """The latest estimate (None before the first sample)."""
        return self._estimate

    def update(
        self, positions_pulse: Sequence[int], velocities_units: Sequence[int], stamp_s: float
    ) -> OdometryEstimate | None:
        """Integrate one encoder sample of the four servos (motor_ids order) taken at ``stamp_s``.

        Values may be given as the SDK reads them (unsigned 32-bit) or signed. Returns the new
        estimate, or the previous one when the sample was dropped.
        """
        if len(positions_pulse) != 4 or len(velocities_units) != 4:
            raise ValueError("odometry needs four positions and four velocities (FL, FR, BL, BR)")
        positions = tuple(to_int32(int(p)) for p in positions_pulse)
        wheels = self.kinematics.from_velocity_units([to_int32(int(v)) for v in velocities_units])
        if self._last_positions is None or self._last_stamp_s is None:
            self._last_positions, self._last_stamp_s = positions, stamp_s
            return self._publish(stamp_s, wheels)
        dt_s = stamp_s - self._last_stamp_s
        if not (math.isfinite(dt_s) and dt_s > 0):
            self.dropped["stamp_not_increasing"] += 1
            return self._estimate
        deltas = [int32_delta(new, old) for new, old in zip(positions, self._last_positions, strict=True)]
        self._last_positions, self._last_stamp_s = positions, stamp_s
        max_pulses = self._drive.odom_max_wheel_rpm / 60.0 * dt_s * self._drive.encoder_pulses_per_rev
        if any(abs(delta) > max_pulses for delta in deltas):
            self.dropped["encoder_discontinuity"] += 1
            return self._estimate
        metres = [
            self.kinematics.pulses_to_m(sign * delta)
            for delta, sign in zip(deltas, self._drive.motor_directions, strict=True)
        ]
        s_left = 0.5 * (metres[LEFT_MOTORS[0]] + metres[LEFT_MOTORS[1]])
        s_right = 0.5 * (metres[RIGHT_MOTORS[0]] + metres[RIGHT_MOTORS[1]])
        return self.integrate(s_left, s_right, wheels, stamp_s)

    def integrate(
        self, s_left_m: float, s_right_m: float, wheels: WheelSpeeds, stamp_s: float
    ) -> OdometryEstimate:
        """Advance the pose by the side travels ``s_left_m``, ``s_right_m`` and propagate covariance."""
        track = self.kinematics.robot.track_width_m
        ds = 0.5 * (s_left_m + s_right_m)
        dtheta = (s_right_m - s_left_m) / track
        heading = self._yaw + 0.5 * dtheta
        cos_h, sin_h = math.cos(heading), math.sin(heading)
        # Jacobians of the midpoint step with respect to the pose and to (s_L, s_R).
        f_pose = np.array([[1.0, 0.0, -ds * sin_h], [0.0, 1.0, ds * cos_h], [0.0, 0.0, 1.0]])
        f_wheels = np.array(
            [
                [0.5 * cos_h + ds * sin_h / (2 * track), 0.5 * cos_h - ds * sin_h / (2 * track)],
                [0.5 * sin_h - ds * cos_h / (2 * track), 0.5 * sin_h + ds * cos_h / (2 * track)],
                [-1.0 / track, 1.0 / track],
            ]
        )
        k = self._drive.odom_wheel_variance_m2_per_m
        wheel_noise = np.diag([k * abs(s_left_m), k * abs(s_right_m)])
        self._covariance = f_pose @ self._covariance @ f_pose.T + f_wheels @ wheel_noise @ f_wheels.T
        self._x += ds * cos_h
        self._y += ds * sin_h
        self._yaw = wrap_angle(self._yaw + dtheta)
        self._distance_m += abs(ds)
        return self._publish(stamp_s, wheels)

    def _publish(self, stamp_s: float, wheels: WheelSpeeds) -> OdometryEstimate:
        track = self.kinematics.robot.track_width_m
        speed_var = self._drive.odom_wheel_speed_variance_m2_s2
        to_twist = np.array([[0.5, 0.5], [-1.0 / track, 1.0 / track]])
        twist_covariance = to_twist @ (speed_var * np.eye(2)) @ to_twist.T
        self._estimate = OdometryEstimate(
            stamp_s=stamp_s,
            pose=Pose2D(self._x, self._y, self._yaw),
            twist=self.kinematics.forward(wheels),
            pose_covariance=self._covariance.copy(),
            twist_covariance=twist_covariance,
            wheels=wheels,
            distance_m=self._distance_m,
        )
        return self._estimate
