"""Wheel odometry + LiDAR-inertial odometry fusion: an extended Kalman filter with wheel-slip states.

The spin and stuck detectors need the body's true forward speed and yaw rate, including
when the wheels turn and the body does not. The filter therefore keeps the wheels' own
view apart from the body's motion:

    state  = [x, y, yaw, v, w, slip_v, slip_w]      (map frame; m, m, rad, m/s, rad/s, m/s, rad/s)
    wheels = [v + slip_v, w + slip_w]                (the encoders measure body motion plus slip)
    LIO    = [x, y, yaw]                             (FAST-LIO's /Odometry pose)

Pose follows the unicycle model with midpoint integration; v and w are random walks;
each slip is a first-order Gauss-Markov process that decays slowly towards zero. With
LIO poses, v and w follow the body and the slip takes up the difference; in a LIO
dropout the filter coasts on the wheels (less the slip it learned), and the covariance
grows. Slip changes little most of the time (so v and w stay smooth) and suddenly when
the robot bogs down or breaks free: while the whitened LIO innovations lean one way, the
slip process noise is inflated so that the filter re-learns the slip within about a
second. LIO poses far outside the predicted covariance are gated and counted; many in a
row mean the LIO relocalised, and the pose is re-initialised on it.

Why an EKF and not a UKF: only the motion model is non-linear, and mildly so (a rotation
by yaw over one 20 ms step); both measurement models are linear, so sigma points would
buy no accuracy and cost 15 model evaluations per step. filterpy's
``ExtendedKalmanFilter`` holds the state and does the measurement updates (Joseph form,
with a yaw-wrapping residual); prediction uses the motion model below, because
filterpy's own ``predict`` is the linear ``x = F x + B u``.

Time comes only from the stamps passed in. Each stream's stamps must increase; a
measurement older than the newest one of the other stream (FAST-LIO poses come late) is
fused in stamp order by rewinding to a stored snapshot and replaying what followed.
"""

from __future__ import annotations

import copy
import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from filterpy.kalman import ExtendedKalmanFilter

from m4bt.config import DriveConfig, EstimationConfig, RobotConfig
from m4bt.hardware.kinematics import DifferentialKinematics, WheelSpeeds, wrap_angle
from m4bt.types import Pose2D, Twist2D

FloatArray = npt.NDArray[np.float64]

STATE_NAMES = ("x", "y", "yaw", "v", "w", "slip_v", "slip_w")
"""Order of the state vector and of the rows and columns of :attr:`StateEstimate.covariance`."""
X, Y, YAW, V, W, SLIP_V, SLIP_W = range(len(STATE_NAMES))
STATE_SIZE = len(STATE_NAMES)

_POSE = [X, Y, YAW]
_TWIST = [V, W]
_H_WHEEL = np.zeros((2, STATE_SIZE))
_H_WHEEL[0, [V, SLIP_V]] = 1.0
_H_WHEEL[1, [W, SLIP_W]] = 1.0
_H_LIO = np.zeros((3, STATE_SIZE))
_H_LIO[[0, 1, 2], _POSE] = 1.0
_COVARIANCE_SYMMETRY_TOLERANCE = 1e-9
"""Relative asymmetry tolerated in a reported covariance (float round-off of a message)."""


@dataclass
class EstimatorCounts:
    """What happened to the measurements passed in (each counted once, at its final outcome)."""

    wheel_fused: int = 0
    lio_fused: int = 0
    """LIO poses that entered the estimate: fused, the first one, and the resets."""
    lio_gated: int = 0
    """LIO poses rejected by the innovation gate."""
    lio_resets: int = 0
    """Re-initialisations on the LIO after ``lio_reset_after_rejections`` rejections in a row."""
    non_finite_dropped: int = 0
    """Measurements with a NaN or infinite stamp, value or pose."""
    bad_covariance_dropped: int = 0
    """LIO poses whose covariance is not a finite, symmetric, positive semi-definite 3 x 3."""
    implausible_wheel_dropped: int = 0
    """Wheel readings with a side faster than ``DriveConfig.odom_max_wheel_rpm``."""
    backwards_dropped: int = 0
    """Measurements whose stamp is not later than the previous one of the same stream."""
    too_late_dropped: int = 0
    """Measurements older than the replay window."""
    replays: int = 0
    """Late measurements fused by rewinding and replaying (information, not an error)."""


@dataclass(frozen=True)
class StateEstimate:
    """The fused state at ``stamp_s``.

    ``pose`` is in the LIO's map frame (the odom origin until the first LIO pose); ``twist``
    is the body's forward speed and yaw rate; ``slip`` is the wheels' reading minus the
    body's motion. ``covariance`` is 7 x 7 over :data:`STATE_NAMES`.
    """

    stamp_s: float
    pose: Pose2D
    twist: Twist2D
    slip: Twist2D
    covariance: FloatArray
    lio_stale: bool
    """No LIO pose fused within ``lio_stale_timeout_s`` (or none yet)."""
    wheel_stale: bool
    """No wheel odometry fused within ``wheel_stale_timeout_s`` (or none yet)."""
    counts: EstimatorCounts

    @property
    def pose_covariance(self) -> FloatArray:
        """3 x 3 covariance of (x, y, yaw) in m^2 and rad^2."""
        return self.covariance[np.ix_(_POSE, _POSE)]

    @property
    def twist_covariance(self) -> FloatArray:
        """2 x 2 covariance of (v, w) in (m/s)^2 and (rad/s)^2."""
        return self.covariance[np.ix_(_TWIST, _TWIST)]


class _Outcome(enum.Enum):
    """What fusing one measurement did; decides which counter it adds to."""

    WHEEL_FUSED = "wheel_fused"
    LIO_FUSED = "lio_fused"
    LIO_GATED = "lio_gated"
    LIO_RESET = "lio_reset"


@dataclass(frozen=True)
class _WheelReading:
    v_mps: float
    w_rad_s: float


@dataclass(frozen=True)
class _LioReading:
    pose: FloatArray
    """(x, y, yaw) in m, m, rad."""
    noise: FloatArray
    """3 x 3 measurement covariance R."""


@dataclass
class _Memory:
    """Everything the filter carries from one measurement to the next."""

    stamp_s: float
    x: FloatArray
    p: FloatArray
    lio_initialised: bool = False
    consecutive_rejections: int = 0
    innovation_bias: FloatArray = field(default_factory=lambda: np.zeros(len(_POSE)))
    """Running mean of the whitened LIO innovations (near zero while the model holds)."""
    slip_noise_scale: float = 1.0
    """Factor on the slip process noise; above 1 while wheels and LIO disagree."""
    last_lio_fused_s: float | None = None
    last_wheel_fused_s: float | None = None

    def copy(self) -> _Memory:
        return _Memory(
            self.stamp_s,
            self.x.copy(),
            self.p.copy(),
            self.lio_initialised,
            self.consecutive_rejections,
            self.innovation_bias.copy(),
            self.slip_noise_scale,
            self.last_lio_fused_s,
            self.last_wheel_fused_s,
        )


@dataclass
class _Event:
    """A fused measurement kept for replay, with the filter's memory just after it."""

    stamp_s: float
    reading: _WheelReading | _LioReading
    outcome: _Outcome
    after: _Memory


def _pose_residual(measured: FloatArray, predicted: FloatArray) -> FloatArray:
    """LIO innovation with the yaw difference wrapped, so -pi + e against pi - e is 2e, not 2 pi."""
    residual = measured - predicted
    residual[2] = wrap_angle(float(residual[2]))
    return residual


class StateEstimator:
    """Fuses wheel odometry and LIO poses into pose, smooth velocities, slip and stale flags.

    Cheap per call (7-state matrices). Not thread-safe: call it from one thread.
    """

    def __init__(self, config: EstimationConfig, drive: DriveConfig, robot: RobotConfig) -> None:
        self._config = config
        self._kinematics = DifferentialKinematics(drive, robot)
        self._max_wheel_rpm = drive.odom_max_wheel_rpm
        # v = (v_L + v_R) / 2 and w = (v_R - v_L) / L of two independent side speeds.
        wheel_var = drive.odom_wheel_speed_variance_m2_s2
        self._wheel_noise = np.diag([wheel_var / 2.0, 2.0 * wheel_var / robot.track_width_m**2])
        self._default_lio_noise = np.diag(
            [config.lio_position_std_m**2, config.lio_position_std_m**2, config.lio_yaw_std_rad**2]
        )
        self._lio_noise_floor = np.diag(
            [
                config.lio_min_position_std_m**2,
                config.lio_min_position_std_m**2,
                config.lio_min_yaw_std_rad**2,
            ]
        )
        # At rest at the odom origin. The pose is exact there by definition of the odom frame;
        # the first LIO pose re-initialises it in the map frame. Speeds may be anything the
        # drive allows; the slips start at their stationary spread.
        initial_p = np.diag(
            [
                0.0,
                0.0,
                0.0,
                drive.max_speed_mps**2,
                drive.max_yaw_rate_rad_s**2,
                config.slip_speed_noise_density**2 * config.slip_time_constant_s / 2.0,
                config.slip_yaw_rate_noise_density**2 * config.slip_time_constant_s / 2.0,
            ]
        )
        self._ekf = ExtendedKalmanFilter(dim_x=STATE_SIZE, dim_z=3)
        self._memory: _Memory | None = None
        self._initial = _Memory(stamp_s=-math.inf, x=np.zeros(STATE_SIZE), p=initial_p)
        self._base = self._initial.copy()
        """Memory before the oldest event kept in ``_history``: where a replay may start."""
        self._history: list[_Event] = []
        self._last_wheel_stamp_s = -math.inf
        self._last_lio_stamp_s = -math.inf
        self._counts = EstimatorCounts()

    # ---------------------------------------------------------------- inputs

    def add_wheel_odometry(self, stamp_s: float, v_mps: float, w_rad_s: float) -> bool:
        """Fuse the body speeds the encoders give at ``stamp_s`` (s): v = (v_L + v_R)/2, w = (v_R - v_L)/L.

        Returns True when fused; False when dropped (the reason is counted).
        """
        stamp_s, v_mps, w_rad_s = float(stamp_s), float(v_mps), float(w_rad_s)
        if not all(math.isfinite(value) for value in (stamp_s, v_mps, w_rad_s)):
            self._counts.non_finite_dropped += 1
            return False
        if self._kinematics.inverse(v_mps, w_rad_s).max_abs_rpm() > self._max_wheel_rpm:
            self._counts.implausible_wheel_dropped += 1
            return False
        if stamp_s <= self._last_wheel_stamp_s:
            self._counts.backwards_dropped += 1
            return False
        if not self._accept_stamp(stamp_s):
            return False
        self._last_wheel_stamp_s = stamp_s
        return self._fuse(stamp_s, _WheelReading(v_mps, w_rad_s)) is _Outcome.WHEEL_FUSED

    def add_wheel_speeds(self, stamp_s: float, wheels: WheelSpeeds) -> bool:
        """Fuse the measured wheel speeds (``OdometryEstimate.wheels``) at ``stamp_s`` (s).

        Converted by the drive's forward kinematics; otherwise as :meth:`add_wheel_odometry`.
        """
        twist = self._kinematics.forward(wheels)
        return self.add_wheel_odometry(stamp_s, twist.v_mps, twist.w_rad_s)

    def add_lio_pose(self, stamp_s: float, pose: Pose2D, covariance: npt.ArrayLike | None = None) -> bool:
        """Fuse a LIO pose (map frame) at ``stamp_s`` (s).

        ``covariance`` is the 3 x 3 covariance of (x, y, yaw) in m^2 and rad^2 (the x, y and
        rot-z rows of ``/Odometry``'s 6 x 6), or None for the configured default. Returns
        True when the pose entered the estimate; False when it was dropped or gated (counted).
        """
        stamp_s = float(stamp_s)
        if not (math.isfinite(stamp_s) and pose.is_finite()):
            self._counts.non_finite_dropped += 1
            return False
        noise = self._lio_noise(covariance)
        if noise is None:
            self._counts.bad_covariance_dropped += 1
            return False
        if stamp_s <= self._last_lio_stamp_s:
            self._counts.backwards_dropped += 1
            return False
        if not self._accept_stamp(stamp_s):
            return False
        self._last_lio_stamp_s = stamp_s
        reading = _LioReading(np.array([pose.x, pose.y, wrap_angle(pose.yaw)]), noise)
        return self._fuse(stamp_s, reading) is not _Outcome.LIO_GATED

    # ---------------------------------------------------------------- output

    def estimate(self, stamp_s: float) -> StateEstimate:
        """The state predicted to ``stamp_s`` (s) from the newest measurement; the filter is not changed.

        A ``stamp_s`` before the newest measurement gives the newest state, not a smoothed
        past one (``StateEstimate.stamp_s`` says which time it holds). Raises ValueError
        for a non-finite ``stamp_s``: that is a caller's bug, not sensor data.
        """
        if not math.isfinite(stamp_s):
            raise ValueError(f"estimate() needs a finite stamp, got {stamp_s!r}")
        memory = self._memory or self._initial
        at_s = max(stamp_s, memory.stamp_s)
        dt_s = at_s - memory.stamp_s if self._memory is not None else 0.0
        x, p = self._predicted(memory.x, memory.p, dt_s, memory.slip_noise_scale)
        return StateEstimate(
            stamp_s=at_s,
            pose=Pose2D(float(x[X]), float(x[Y]), float(x[YAW])),
            twist=Twist2D(float(x[V]), float(x[W])),
            slip=Twist2D(float(x[SLIP_V]), float(x[SLIP_W])),
            covariance=p,
            lio_stale=_is_stale(memory.last_lio_fused_s, at_s, self._config.lio_stale_timeout_s),
            wheel_stale=_is_stale(memory.last_wheel_fused_s, at_s, self._config.wheel_stale_timeout_s),
            counts=copy.copy(self._counts),
        )

    @property
    def counts(self) -> EstimatorCounts:
        """A copy of the counters."""
        return copy.copy(self._counts)

    # ---------------------------------------------------------------- internals

    def _lio_noise(self, covariance: npt.ArrayLike | None) -> FloatArray | None:
        """Measurement covariance R for a LIO pose, or None when ``covariance`` is unusable."""
        if covariance is None:
            return self._default_lio_noise
        try:
            reported = np.asarray(covariance, dtype=np.float64)
        except (TypeError, ValueError):
            return None
        if reported.shape != (3, 3) or not np.all(np.isfinite(reported)):
            return None
        scale = max(float(np.max(np.abs(reported))), 1.0)
        if not np.allclose(reported, reported.T, rtol=0.0, atol=_COVARIANCE_SYMMETRY_TOLERANCE * scale):
            return None
        symmetric = (reported + reported.T) / 2.0
        if np.min(np.linalg.eigvalsh(symmetric)) < -_COVARIANCE_SYMMETRY_TOLERANCE * scale:
            return None
        return symmetric + self._lio_noise_floor

    def _accept_stamp(self, stamp_s: float) -> bool:
        """False (and counted) when ``stamp_s`` is too old to replay."""
        if self._memory is not None and stamp_s < self._base.stamp_s:
            self._counts.too_late_dropped += 1
            return False
        return True

    def _fuse(self, stamp_s: float, reading: _WheelReading | _LioReading) -> _Outcome:
        """Fuse ``reading`` in stamp order, replaying newer events if it came late."""
        if self._memory is None or stamp_s >= self._memory.stamp_s:
            start = self._memory or self._initial
            outcome, after = self._step(start, stamp_s, reading)
            self._history.append(_Event(stamp_s, reading, outcome, after))
            self._tally(outcome, +1)
            self._memory = after
        else:
            self._counts.replays += 1
            insert_at = next(i for i, event in enumerate(self._history) if event.stamp_s > stamp_s)
            memory = self._history[insert_at - 1].after if insert_at > 0 else self._base
            outcome, memory = self._step(memory, stamp_s, reading)
            self._tally(outcome, +1)
            self._history.insert(insert_at, _Event(stamp_s, reading, outcome, memory))
            for event in self._history[insert_at + 1 :]:
                new_outcome, memory = self._step(memory, event.stamp_s, event.reading)
                if new_outcome is not event.outcome:
                    self._tally(event.outcome, -1)
                    self._tally(new_outcome, +1)
                event.outcome, event.after = new_outcome, memory
            self._memory = memory
        self._forget_before(self._memory.stamp_s - self._config.replay_window_s)
        return outcome

    def _forget_before(self, oldest_kept_s: float) -> None:
        """Drop events older than ``oldest_kept_s``; the last one dropped becomes the replay base."""
        keep_from = 0
        while keep_from < len(self._history) - 1 and self._history[keep_from].stamp_s < oldest_kept_s:
            keep_from += 1
        if keep_from:
            self._base = self._history[keep_from - 1].after
            del self._history[:keep_from]

    def _tally(self, outcome: _Outcome, step: int) -> None:
        if outcome is _Outcome.WHEEL_FUSED:
            self._counts.wheel_fused += step
        elif outcome is _Outcome.LIO_GATED:
            self._counts.lio_gated += step
        else:
            self._counts.lio_fused += step
            if outcome is _Outcome.LIO_RESET:
                self._counts.lio_resets += step

    def _step(
        self, start: _Memory, stamp_s: float, reading: _WheelReading | _LioReading
    ) -> tuple[_Outcome, _Memory]:
        """Predict ``start`` to ``stamp_s`` and fuse ``reading``; ``start`` is not changed."""
        memory = start.copy()
        if math.isfinite(start.stamp_s):
            memory.x, memory.p = self._predicted(
                start.x, start.p, stamp_s - start.stamp_s, start.slip_noise_scale
            )
        memory.stamp_s = stamp_s
        if isinstance(reading, _WheelReading):
            self._update(memory, np.array([reading.v_mps, reading.w_rad_s]), _H_WHEEL, self._wheel_noise)
            memory.last_wheel_fused_s = stamp_s
            return _Outcome.WHEEL_FUSED, memory
        return self._fuse_lio(memory, reading), memory

    def _fuse_lio(self, memory: _Memory, reading: _LioReading) -> _Outcome:
        """Gate, fuse or re-initialise on one LIO pose, changing ``memory``."""
        outcome = _Outcome.LIO_FUSED
        if memory.lio_initialised:
            innovation = _pose_residual(reading.pose, memory.x[_POSE])
            innovation_cov = _H_LIO @ memory.p @ _H_LIO.T + reading.noise
            whitened = np.linalg.solve(np.linalg.cholesky(innovation_cov), innovation)
            distance_sq = float(whitened @ whitened)
            if distance_sq > self._config.lio_gate_chi2:
                memory.consecutive_rejections += 1
                if memory.consecutive_rejections < self._config.lio_reset_after_rejections:
                    return _Outcome.LIO_GATED
                outcome = _Outcome.LIO_RESET
        if outcome is _Outcome.LIO_FUSED and memory.lio_initialised:
            self._adapt_slip_noise(memory, whitened)
            self._update(memory, reading.pose, _H_LIO, reading.noise, _pose_residual)
        else:
            # First pose, or the LIO relocalised: take its pose, keep the velocity and slip.
            memory.x[_POSE] = reading.pose
            memory.p[_POSE, :] = 0.0
            memory.p[:, _POSE] = 0.0
            memory.p[np.ix_(_POSE, _POSE)] = reading.noise
            memory.innovation_bias = np.zeros(len(_POSE))
            memory.lio_initialised = True
        memory.consecutive_rejections = 0
        memory.last_lio_fused_s = memory.stamp_s
        return outcome

    def _adapt_slip_noise(self, memory: _Memory, whitened: FloatArray) -> None:
        """Fold one whitened LIO innovation into the running bias and set the slip noise factor.

        While the model holds, whitened innovations are white with unit covariance, so their
        running mean stays near zero. Slip starting or ending makes them lean one way: the
        mean's squared norm, scaled to unit variance, then exceeds the threshold.
        """
        config = self._config
        if memory.last_lio_fused_s is None:
            return
        since_s = memory.stamp_s - memory.last_lio_fused_s
        weight = 1.0 - math.exp(-since_s / config.slip_adaptation_time_constant_s)
        if weight <= 0.0:
            return
        memory.innovation_bias = memory.innovation_bias + weight * (whitened - memory.innovation_bias)
        statistic = float(memory.innovation_bias @ memory.innovation_bias) * (2.0 - weight) / weight
        excess = max(0.0, statistic - config.slip_adaptation_threshold)
        memory.slip_noise_scale = 1.0 + config.slip_adaptation_gain * excess

    def _update(
        self,
        memory: _Memory,
        measured: FloatArray,
        jacobian: FloatArray,
        noise: FloatArray,
        residual: Callable[[FloatArray, FloatArray], FloatArray] = np.subtract,
    ) -> None:
        """filterpy's EKF update (Joseph form) of ``memory`` with a linear measurement."""
        self._ekf.x, self._ekf.P = memory.x, memory.p
        self._ekf.update(
            measured, HJacobian=lambda _x: jacobian, Hx=lambda x: jacobian @ x, R=noise, residual=residual
        )
        memory.x = np.asarray(self._ekf.x, dtype=np.float64)
        memory.x[YAW] = wrap_angle(float(memory.x[YAW]))
        memory.p = np.asarray(self._ekf.P, dtype=np.float64)

    def _predicted(
        self, x: FloatArray, p: FloatArray, dt_s: float, slip_noise_scale: float
    ) -> tuple[FloatArray, FloatArray]:
        """State and covariance ``dt_s`` seconds later under the skid-steer motion model."""
        if dt_s <= 0.0:
            return x.copy(), p.copy()
        config = self._config
        yaw_mid = float(x[YAW] + x[W] * dt_s / 2.0)
        cos_mid, sin_mid = math.cos(yaw_mid), math.sin(yaw_mid)
        distance_m = float(x[V]) * dt_s
        slip_decay = math.exp(-dt_s / config.slip_time_constant_s)

        predicted = x.copy()
        predicted[X] += distance_m * cos_mid
        predicted[Y] += distance_m * sin_mid
        predicted[YAW] = wrap_angle(float(x[YAW] + x[W] * dt_s))
        predicted[SLIP_V] *= slip_decay
        predicted[SLIP_W] *= slip_decay

        jacobian = np.eye(STATE_SIZE)
        jacobian[X, YAW] = -distance_m * sin_mid
        jacobian[X, V] = dt_s * cos_mid
        jacobian[X, W] = -distance_m * sin_mid * dt_s / 2.0
        jacobian[Y, YAW] = distance_m * cos_mid
        jacobian[Y, V] = dt_s * sin_mid
        jacobian[Y, W] = distance_m * cos_mid * dt_s / 2.0
        jacobian[YAW, W] = dt_s
        jacobian[SLIP_V, SLIP_V] = slip_decay
        jacobian[SLIP_W, SLIP_W] = slip_decay

        # Exact discretisation of the Gauss-Markov slip: stationary variance q^2 tau / 2.
        slip_keep = slip_noise_scale * (1.0 - slip_decay**2) * config.slip_time_constant_s / 2.0
        process_noise = np.diag(
            [
                config.position_process_noise_density**2 * dt_s,
                config.position_process_noise_density**2 * dt_s,
                config.yaw_process_noise_density**2 * dt_s,
                config.speed_process_noise_density**2 * dt_s,
                config.yaw_rate_process_noise_density**2 * dt_s,
                config.slip_speed_noise_density**2 * slip_keep,
                config.slip_yaw_rate_noise_density**2 * slip_keep,
            ]
        )
        covariance = jacobian @ p @ jacobian.T + process_noise
        return predicted, (covariance + covariance.T) / 2.0


def _is_stale(last_fused_s: float | None, now_s: float, timeout_s: float) -> bool:
    """True when nothing was fused yet or the newest fusion is older than ``timeout_s``."""
    return last_fused_s is None or now_s - last_fused_s > timeout_s
