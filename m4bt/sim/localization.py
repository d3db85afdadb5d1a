"""Simulated localisation: a FAST-LIO stand-in and the wheel servos' encoders.

On M4, FAST-LIO gives the pose in the map frame and the wheel encoders give odometry; the
state estimator (:mod:`m4bt.hardware.estimation`) fuses the two. The simulator produces both
streams from the ground truth, with the errors that matter to the detectors:

* :class:`SimulatedLio` is the ground-truth pose plus white noise and a drift that grows with
  the distance driven (a random walk per metre), at ``SimConfig.lio_rate_hz``. It follows the
  body, so when the wheels spin against a step the LIO pose stands still.
* :class:`SimulatedEncoders` turns each side's *wheel* travel (not the body's) into the four
  servos' multi-turn Present Position (pulses) and Present Velocity (register units), the
  registers the real drive reads. :class:`m4bt.hardware.kinematics.WheelOdometry` integrates
  them exactly as on the robot, so slip and spinning wheels show up as odometry error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from m4bt.config import DriveConfig, RobotConfig, SimConfig
from m4bt.hardware.kinematics import LEFT_MOTORS, DifferentialKinematics, wrap_angle
from m4bt.types import Pose2D


@dataclass(frozen=True)
class LioPose:
    """One simulated FAST-LIO ``/Odometry`` pose in the map frame at ``stamp_s``.

    ``covariance`` is 3 x 3 over (x, y, yaw): the white noise only, as FAST-LIO reports its
    own uncertainty without knowing its drift.
    """

    stamp_s: float
    pose: Pose2D
    covariance: npt.NDArray[np.float64]


class SimulatedLio:
    """Ground truth + white noise + distance-driven random-walk drift, sampled at the LIO rate.

    The drift is an offset added to x, y and yaw; each of its components takes a Gaussian step
    of variance ``drift^2 * distance`` for every ``distance`` metres the body moves (so a robot at
    rest, or one whose wheels spin in place, does not drift).
    """

    def __init__(self, config: SimConfig, rng: np.random.Generator) -> None:
        self._config = config
        self._rng = rng
        self._drift = np.zeros(3)
        self._last_truth: Pose2D | None = None
        self._covariance = np.diag(
            [config.lio_position_noise_m**2, config.lio_position_noise_m**2, config.lio_yaw_noise_rad**2]
        )

    @property
    def period_s(self) -> float:
        """Time between two LIO poses."""
        return 1.0 / self._config.lio_rate_hz

    @property
    def drift(self) -> tuple[float, float, float]:
        """The current drift offset (x m, y m, yaw rad)."""
        return (float(self._drift[0]), float(self._drift[1]), float(self._drift[2]))

    def measure(self, truth: Pose2D, stamp_s: float) -> LioPose:
        """The LIO pose of the body at ground-truth pose ``truth`` at ``stamp_s``."""
        config = self._config
        if self._last_truth is not None:
            moved_m = math.hypot(truth.x - self._last_truth.x, truth.y - self._last_truth.y)
            spread = np.array(
                [
                    config.lio_drift_m_per_sqrt_m,
                    config.lio_drift_m_per_sqrt_m,
                    config.lio_yaw_drift_rad_per_sqrt_m,
                ]
            )
            self._drift += spread * math.sqrt(moved_m) * self._rng.standard_normal(3)
        self._last_truth = truth
        noise = self._rng.standard_normal(3) * np.array(
            [config.lio_position_noise_m, config.lio_position_noise_m, config.lio_yaw_noise_rad]
        )
        pose = Pose2D(
            truth.x + float(self._drift[0] + noise[0]),
            truth.y + float(self._drift[1] + noise[1]),
            wrap_angle(truth.yaw + float(self._drift[2] + noise[2])),
        )
        return LioPose(stamp_s, pose, self._covariance.copy())


class SimulatedEncoders:
    """The four wheel servos' Present Position and Present Velocity for simulated wheel motion.

    Positions accumulate without bound (the XM540's multi-turn counter) and are rounded to whole
    pulses when read; velocities are rounded to whole register units. Both carry the servos'
    mounting signs (``DriveConfig.motor_directions``), so the readings are what the bus returns.
    """

    def __init__(self, drive: DriveConfig, robot: RobotConfig) -> None:
        self._kinematics = DifferentialKinematics(drive, robot)
        self._drive = drive
        self._wheel_radius_m = robot.wheel_radius_m
        self._metres_per_pulse = self._kinematics.pulses_to_m(1.0)
        self._signs = np.array(drive.motor_directions, dtype=np.float64)
        self._is_left = np.isin(np.arange(4), LEFT_MOTORS)
        self._pulses = np.zeros(4)
        self._velocity_rpm = np.zeros(4)

    def advance(self, left_m: float, right_m: float, left_mps: float, right_mps: float) -> None:
        """Turn the left and right wheel pairs by ``left_m`` and ``right_m`` of surface travel; their
        speeds are now ``left_mps`` and ``right_mps`` (positive drives the robot forward)."""
        travel = np.where(self._is_left, left_m, right_m)
        self._pulses += self._signs * travel / self._metres_per_pulse
        speed = np.where(self._is_left, left_mps, right_mps)
        self._velocity_rpm = self._signs * 60.0 * speed / (2.0 * math.pi * self._wheel_radius_m)

    def positions_pulse(self) -> tuple[int, int, int, int]:
        """Present Position of the four servos (motor_ids order), whole pulses."""
        p = np.rint(self._pulses).astype(np.int64)
        return (int(p[0]), int(p[1]), int(p[2]), int(p[3]))

    def velocities_units(self) -> tuple[int, int, int, int]:
        """Present Velocity of the four servos (motor_ids order), whole register units."""
        gear_rpm = self._velocity_rpm / self._drive.gear_ratio
        u = np.rint(gear_rpm / self._drive.velocity_unit_rpm).astype(np.int64)
        return (int(u[0]), int(u[1]), int(u[2]), int(u[3]))
