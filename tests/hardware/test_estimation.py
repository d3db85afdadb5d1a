"""The wheel + LIO state estimator against simulated drives: slip, turns, outliers, dropouts, bad input."""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pytest

from m4bt.config import ControllerConfig, DetectorConfig, DriveConfig, EstimationConfig, RobotConfig
from m4bt.hardware.estimation import StateEstimate, StateEstimator
from m4bt.hardware.kinematics import DifferentialKinematics, WheelSpeeds, wrap_angle
from m4bt.types import Pose2D

WHEEL_RATE_HZ = 50.0
LIO_RATE_HZ = 10.0
WHEEL_NOISE_MPS = math.sqrt(DriveConfig().odom_wheel_speed_variance_m2_s2)
LIO_NOISE_M = 0.01
LIO_NOISE_RAD = 0.005
LIO_COVARIANCE = np.diag([LIO_NOISE_M**2, LIO_NOISE_M**2, LIO_NOISE_RAD**2])
# Tracking tolerances once settled: a few times the sensor noise, and well inside the spin
# detector's thresholds (|v_x| < 0.05 m/s, |w_z| > 0.3 rad/s) so that noise cannot fake a spin.
POSITION_TOLERANCE_M = 0.04
YAW_TOLERANCE_RAD = 0.03
SPEED_TOLERANCE_MPS = 0.04
YAW_RATE_TOLERANCE_RAD_S = 0.08

KINEMATICS = DifferentialKinematics(DriveConfig(), RobotConfig())
ORIGIN = Pose2D(0.0, 0.0, 0.0)
SEEDS = (0, 1, 2)
"""Noise seeds for the tracking scenarios (each passes for every seed from 0 to 24)."""

Motion = Callable[[float], tuple[float, float]]
"""Time (s) -> (v m/s, w rad/s)."""


@dataclass
class Run:
    """What a simulated drive produced: truth and estimates at every wheel step."""

    estimator: StateEstimator
    stamps_s: list[float] = field(default_factory=list)
    truth: list[Pose2D] = field(default_factory=list)
    true_twist: list[tuple[float, float]] = field(default_factory=list)
    wheel_twist: list[tuple[float, float]] = field(default_factory=list)
    estimates: list[StateEstimate] = field(default_factory=list)

    def at(self, stamp_s: float) -> int:
        """Index of the first step at or after ``stamp_s``."""
        return int(np.searchsorted(self.stamps_s, stamp_s - 1e-9))


def drive(
    duration_s: float,
    body: Motion,
    wheels: Callable[[float, float, float], tuple[float, float]] = lambda _t, v, w: (v, w),
    lio_available: Callable[[float], bool] = lambda _t: True,
    start: Pose2D = ORIGIN,
    estimator: StateEstimator | None = None,
    lio_latency_s: float = 0.0,
    seed: int = 0,
) -> Run:
    """Drive the body at ``body(t)``; the wheels read ``wheels(t, v, w)`` (slip goes there).

    Wheel odometry at 50 Hz and LIO poses at 10 Hz (both with noise) go to the estimator in
    arrival order; a LIO pose arrives ``lio_latency_s`` after its stamp.
    """
    rng = np.random.default_rng(seed)
    run = Run(estimator or StateEstimator(EstimationConfig(), DriveConfig(), RobotConfig()))
    dt_s = 1.0 / WHEEL_RATE_HZ
    lio_every = round(WHEEL_RATE_HZ / LIO_RATE_HZ)
    x, y, yaw = start.x, start.y, start.yaw
    pending_lio: list[tuple[float, Pose2D]] = []
    for step in range(round(duration_s * WHEEL_RATE_HZ) + 1):
        t = step * dt_s
        v, w = body(t)
        if step:  # exact arc over the last step with the previous command
            v_prev, w_prev = run.true_twist[-1]
            if abs(w_prev) > 1e-9:
                x += v_prev / w_prev * (math.sin(yaw + w_prev * dt_s) - math.sin(yaw))
                y -= v_prev / w_prev * (math.cos(yaw + w_prev * dt_s) - math.cos(yaw))
            else:
                x += v_prev * dt_s * math.cos(yaw)
                y += v_prev * dt_s * math.sin(yaw)
            yaw += w_prev * dt_s
        wheel_v, wheel_w = wheels(t, v, w)
        ideal = KINEMATICS.inverse(wheel_v, wheel_w)
        noise_rpm = KINEMATICS.mps_to_rpm(1.0) * rng.normal(0.0, WHEEL_NOISE_MPS, 2)
        measured_wheels = WheelSpeeds(ideal.left_rpm + noise_rpm[0], ideal.right_rpm + noise_rpm[1])
        run.estimator.add_wheel_speeds(t, measured_wheels)
        if step % lio_every == 0 and lio_available(t):
            measured = Pose2D(
                x + rng.normal(0.0, LIO_NOISE_M),
                y + rng.normal(0.0, LIO_NOISE_M),
                wrap_angle(yaw + rng.normal(0.0, LIO_NOISE_RAD)),
            )
            pending_lio.append((t, measured))
        while pending_lio and pending_lio[0][0] + lio_latency_s <= t + 1e-9:
            run.estimator.add_lio_pose(*pending_lio.pop(0), LIO_COVARIANCE)
        run.stamps_s.append(t)
        run.truth.append(Pose2D(x, y, wrap_angle(yaw)))
        run.true_twist.append((v, w))
        run.wheel_twist.append((wheel_v, wheel_w))
        run.estimates.append(run.estimator.estimate(t))
    for stamp_s, measured in pending_lio:  # the last poses arrive after the drive
        run.estimator.add_lio_pose(stamp_s, measured, LIO_COVARIANCE)
    return run


def position_error_m(estimate: StateEstimate, truth: Pose2D) -> float:
    return math.hypot(estimate.pose.x - truth.x, estimate.pose.y - truth.y)


def yaw_error_rad(estimate: StateEstimate, truth: Pose2D) -> float:
    return abs(wrap_angle(estimate.pose.yaw - truth.yaw))


@pytest.mark.parametrize("seed", SEEDS)
def test_wheel_slip_shows_the_body_standing_still_while_the_wheels_turn(seed: int) -> None:
    """Wheels at 0.3 m/s from t = 2 s, body stuck (LIO poses stay put): v_x must drop below the
    spin detector's threshold while the wheel speed stays high, and the slip must hold the difference."""
    detectors = DetectorConfig()
    run = drive(
        8.0,
        body=lambda t: (0.0, 0.0),
        wheels=lambda t, v, w: (0.3 if t >= 2.0 else 0.0, 0.0),
        start=Pose2D(1.0, -2.0, 0.5),
        seed=seed,
    )
    spinning = run.estimates[run.at(3.0) :]
    speeds = np.array([e.twist.v_mps for e in spinning])
    assert np.all(np.abs(speeds) < detectors.spin_forward_speed_mps), speeds.max()
    assert np.all(np.array([w for w, _ in run.wheel_twist[run.at(3.0) :]]) == 0.3)
    assert spinning[-1].slip.v_mps == pytest.approx(0.3, abs=SPEED_TOLERANCE_MPS)
    assert position_error_m(spinning[-1], run.truth[-1]) < POSITION_TOLERANCE_M
    assert not spinning[-1].lio_stale and not spinning[-1].wheel_stale
    onset = [e.twist.v_mps for e in run.estimates[run.at(2.0) : run.at(3.0)]]
    print(f"\nslip onset: peak v_x {max(onset):.3f} m/s, v_x after 1 s {onset[-1]:.4f} m/s")


@pytest.mark.parametrize("seed", SEEDS)
def test_slip_while_turning_in_place_keeps_the_true_yaw_rate(seed: int) -> None:
    """Spinning on the spot (w = 0.6 rad/s) with the tracks spinning forward as well: the
    estimate must show |w_z| > 0.3 and |v_x| < 0.05 - exactly the spin detector's condition."""
    detectors = DetectorConfig()
    run = drive(
        6.0,
        body=lambda t: (0.0, 0.6),
        wheels=lambda t, v, w: (0.25, 0.9),
        seed=seed,
    )
    settled = run.estimates[run.at(1.5) :]
    assert all(abs(e.twist.v_mps) < detectors.spin_forward_speed_mps for e in settled)
    assert all(abs(e.twist.w_rad_s) > detectors.spin_yaw_rate_rad_s for e in settled)
    last_second = [e.twist.w_rad_s for e in run.estimates[run.at(5.0) :]]
    assert np.mean(last_second) == pytest.approx(0.6, abs=0.03)


@pytest.mark.parametrize("seed", SEEDS)
def test_straight_driving_converges_to_the_truth(seed: int) -> None:
    run = drive(10.0, body=lambda t: (min(0.25, 0.5 * t), 0.0), start=Pose2D(-3.0, 4.0, -2.0), seed=seed)
    settled = list(zip(run.estimates[run.at(3.0) :], run.truth[run.at(3.0) :], strict=True))
    assert max(position_error_m(e, truth) for e, truth in settled) < POSITION_TOLERANCE_M
    assert max(yaw_error_rad(e, truth) for e, truth in settled) < YAW_TOLERANCE_RAD
    assert max(abs(e.twist.v_mps - 0.25) for e, _ in settled) < SPEED_TOLERANCE_MPS
    assert max(abs(e.twist.w_rad_s) for e, _ in settled) < YAW_RATE_TOLERANCE_RAD_S
    assert run.estimates[-1].counts.lio_gated == 0


@pytest.mark.parametrize("seed", SEEDS)
def test_turning_with_skid_steer_yaw_overestimate_converges_to_the_truth(seed: int) -> None:
    """Skid-steer wheels overstate the yaw rate when turning (here by 40 %); LIO yaw corrects it."""
    run = drive(12.0, body=lambda t: (0.2, 0.5), wheels=lambda t, v, w: (v, 1.4 * w), seed=seed)
    settled = list(zip(run.estimates[run.at(4.0) :], run.truth[run.at(4.0) :], strict=True))
    assert max(position_error_m(e, truth) for e, truth in settled) < POSITION_TOLERANCE_M
    assert max(yaw_error_rad(e, truth) for e, truth in settled) < YAW_TOLERANCE_RAD
    assert max(abs(e.twist.w_rad_s - 0.5) for e, _ in settled) < YAW_RATE_TOLERANCE_RAD_S
    assert max(abs(e.twist.v_mps - 0.2) for e, _ in settled) < SPEED_TOLERANCE_MPS
    assert settled[-1][0].slip.w_rad_s == pytest.approx(0.2, abs=YAW_RATE_TOLERANCE_RAD_S)


@pytest.mark.parametrize("seed", SEEDS)
def test_breaking_free_after_slip_follows_the_body_again(seed: int) -> None:
    """Stuck with the wheels spinning until t = 4 s, then the body moves at the wheel speed:
    the slip estimate must unwind and v_x follow the body (what the stuck detector's
    progress and the spin detector's reset rely on)."""
    run = drive(
        8.0, body=lambda t: (0.0 if t < 4.0 else 0.3, 0.0), wheels=lambda t, v, w: (0.3, 0.0), seed=seed
    )
    moving = run.estimates[run.at(5.5) :]
    assert max(abs(e.twist.v_mps - 0.3) for e in moving) < SPEED_TOLERANCE_MPS
    assert abs(moving[-1].slip.v_mps) < SPEED_TOLERANCE_MPS
    assert moving[-1].counts.lio_gated == 0


@pytest.mark.parametrize("seed", SEEDS)
def test_accelerations_at_the_controller_limits_are_tracked_without_gating(seed: int) -> None:
    """Speed ramps at ControllerConfig's acceleration limits: the random-walk velocity model must
    keep up (too little process noise would lag, take the ramps for slip, and gate good poses)."""
    limits = ControllerConfig()

    def ramp(t: float, start_s: float, rate: float, top: float) -> float:
        return min(max((t - start_s) * rate, 0.0), top)

    def body(t: float) -> tuple[float, float]:
        v = ramp(t, 1.0, limits.max_accel_mps2, 0.3) - ramp(t, 4.0, limits.max_accel_mps2, 0.3)
        w = ramp(t, 2.0, limits.max_yaw_accel_rad_s2, 0.5) - ramp(t, 5.0, limits.max_yaw_accel_rad_s2, 1.0)
        return v, w

    run = drive(8.0, body=body, seed=seed)
    speed_errors = [abs(e.twist.v_mps - v) for e, (v, _) in zip(run.estimates, run.true_twist, strict=True)]
    yaw_rate_errors = [
        abs(e.twist.w_rad_s - w) for e, (_, w) in zip(run.estimates, run.true_twist, strict=True)
    ]
    assert max(speed_errors[run.at(0.5) :]) < 0.06
    assert max(yaw_rate_errors[run.at(0.5) :]) < 0.15
    assert run.estimates[-1].counts.lio_gated == 0
    assert (
        max(position_error_m(e, t) for e, t in zip(run.estimates, run.truth, strict=True))
        < POSITION_TOLERANCE_M
    )


def test_outlier_lio_pose_is_gated_and_counted() -> None:
    estimator = StateEstimator(EstimationConfig(), DriveConfig(), RobotConfig())
    run = drive(3.0, body=lambda t: (0.2, 0.0), estimator=estimator)
    before = estimator.estimate(3.0)
    truth = run.truth[-1]
    jumped = Pose2D(truth.x + 1.0, truth.y - 0.5, truth.yaw + 0.4)
    assert estimator.add_lio_pose(3.01, jumped) is False
    after = estimator.estimate(3.01)
    assert after.counts.lio_gated == before.counts.lio_gated + 1
    assert after.counts.lio_fused == before.counts.lio_fused
    assert position_error_m(after, truth) < POSITION_TOLERANCE_M
    # A plausible pose right after is fused again.
    assert estimator.add_lio_pose(3.02, Pose2D(truth.x + 0.004, truth.y, truth.yaw)) is True


def test_lio_that_relocalises_is_followed_after_repeated_rejections() -> None:
    """A LIO that jumps for good (relocalisation) is gated N - 1 times, then re-initialises the pose."""
    config = EstimationConfig()
    estimator = StateEstimator(config, DriveConfig(), RobotConfig())
    drive(2.0, body=lambda t: (0.0, 0.0), estimator=estimator)
    moved = Pose2D(5.0, 5.0, 1.0)
    results = [
        estimator.add_lio_pose(2.0 + 0.1 * (i + 1), moved) for i in range(config.lio_reset_after_rejections)
    ]
    assert results == [False] * (config.lio_reset_after_rejections - 1) + [True]
    estimate = estimator.estimate(3.0)
    assert estimate.counts.lio_resets == 1
    assert estimate.counts.lio_gated == config.lio_reset_after_rejections - 1
    assert (estimate.pose.x, estimate.pose.y, estimate.pose.yaw) == pytest.approx((5.0, 5.0, 1.0), abs=1e-6)


def test_lio_dropout_coasts_on_wheels_with_growing_covariance_then_recovers() -> None:
    config = EstimationConfig()
    run = drive(
        12.0,
        body=lambda t: (0.25, 0.1),
        wheels=lambda t, v, w: (1.03 * v, w),  # a 3 % wheel-radius error makes the coasting drift
        lio_available=lambda t: not 4.0 <= t < 8.0,
    )
    last_lio_before = run.at(3.9)
    dropout = run.estimates[run.at(4.0) : run.at(8.0)]
    variances = [float(np.trace(e.pose_covariance[:2, :2])) for e in dropout]
    assert all(b > a for a, b in itertools.pairwise(variances))
    stale_from = 3.9 + config.lio_stale_timeout_s
    assert not any(e.lio_stale for e in dropout if e.stamp_s <= stale_from - 1e-6)
    assert all(e.lio_stale for e in dropout if e.stamp_s > stale_from + 1e-6)
    assert not any(e.wheel_stale for e in dropout)
    # Coasting keeps tracking: the wheel error makes a few centimetres, not metres, in 4 s.
    drift = [
        position_error_m(e, t) for e, t in zip(dropout, run.truth[run.at(4.0) : run.at(8.0)], strict=True)
    ]
    assert max(drift) < 0.15
    assert abs(dropout[-1].twist.v_mps - 0.25) < 0.05  # the wheels' 3 % error, not more
    # The first pose after the dropout is fused (the covariance grew enough), not gated.
    recovered = run.estimates[run.at(8.0)]
    assert not recovered.lio_stale
    assert float(np.trace(recovered.pose_covariance[:2, :2])) < variances[-1] / 2
    assert run.estimates[-1].counts.lio_gated == 0
    assert position_error_m(run.estimates[-1], run.truth[-1]) < POSITION_TOLERANCE_M
    assert float(np.trace(run.estimates[last_lio_before].pose_covariance)) < variances[0]


def test_slip_learned_before_a_dropout_is_kept_while_coasting() -> None:
    """Stuck with spinning wheels, then the LIO drops out for 2 s: coasting must keep the learned
    slip (the body is still stuck), not jump to the wheel speed."""
    run = drive(
        7.0,
        body=lambda t: (0.0, 0.0),
        wheels=lambda t, v, w: (0.3 if t >= 1.0 else 0.0, 0.0),
        lio_available=lambda t: t < 5.0,
    )
    coasting = run.estimates[run.at(5.0) :]
    # The slip decays only with its 30 s correlation time: 2 s cost it about 7 %.
    assert all(e.slip.v_mps > 0.25 for e in coasting)
    assert all(e.twist.v_mps < 0.1 for e in coasting)
    assert coasting[-1].lio_stale
    assert position_error_m(coasting[-1], run.truth[-1]) < 0.1


def test_wheel_odometry_stopping_sets_wheel_stale() -> None:
    config = EstimationConfig()
    estimator = StateEstimator(config, DriveConfig(), RobotConfig())
    drive(2.0, body=lambda t: (0.1, 0.0), estimator=estimator)
    assert not estimator.estimate(2.0).wheel_stale
    assert not estimator.estimate(2.0 + config.wheel_stale_timeout_s * 0.9).wheel_stale
    assert estimator.estimate(2.0 + config.wheel_stale_timeout_s * 1.1).wheel_stale


def test_nothing_received_is_stale_and_at_the_origin() -> None:
    estimate = StateEstimator(EstimationConfig(), DriveConfig(), RobotConfig()).estimate(5.0)
    assert estimate.lio_stale and estimate.wheel_stale
    assert (estimate.pose.x, estimate.pose.y, estimate.twist.v_mps) == (0.0, 0.0, 0.0)


def test_yaw_wraps_across_plus_minus_pi_without_a_jump() -> None:
    """Turning through yaw = pi: LIO yaws jump from +pi to -pi, the estimate must follow smoothly."""
    run = drive(8.0, body=lambda t: (0.1, 0.4), start=Pose2D(0.0, 0.0, math.pi - 0.8))
    crossed = [e for e, truth in zip(run.estimates, run.truth, strict=True) if truth.yaw < 0]
    assert crossed, "the drive must cross yaw = +-pi"
    settled = list(zip(run.estimates[run.at(1.0) :], run.truth[run.at(1.0) :], strict=True))
    assert max(yaw_error_rad(e, truth) for e, truth in settled) < YAW_TOLERANCE_RAD
    assert max(abs(e.twist.w_rad_s - 0.4) for e, _ in settled) < YAW_RATE_TOLERANCE_RAD_S
    assert all(-math.pi <= e.pose.yaw < math.pi for e in run.estimates)
    assert run.estimates[-1].counts.lio_gated == 0


def test_yaw_innovation_across_the_wrap_is_small() -> None:
    estimator = StateEstimator(EstimationConfig(), DriveConfig(), RobotConfig())
    assert estimator.add_lio_pose(0.0, Pose2D(0.0, 0.0, math.pi - 0.01))
    assert estimator.add_lio_pose(0.1, Pose2D(0.0, 0.0, -math.pi + 0.01))
    estimate = estimator.estimate(0.1)
    assert abs(wrap_angle(estimate.pose.yaw - math.pi)) < 0.011
    assert estimate.counts.lio_gated == 0


def test_late_lio_poses_are_replayed_to_the_same_result_as_in_order() -> None:
    """FAST-LIO poses arrive after the wheel odometry of their instant: fused in stamp order."""
    in_order = drive(5.0, body=lambda t: (0.2, 0.3), seed=3)
    late = drive(5.0, body=lambda t: (0.2, 0.3), seed=3, lio_latency_s=0.07)
    final_in_order, final_late = in_order.estimator.estimate(5.0), late.estimator.estimate(5.0)
    assert final_late.counts.replays > 0
    assert final_late.counts.lio_fused == final_in_order.counts.lio_fused
    assert final_late.counts.too_late_dropped == 0
    np.testing.assert_allclose(final_late.covariance, final_in_order.covariance, atol=1e-9)
    assert final_late.pose.x == pytest.approx(final_in_order.pose.x, abs=1e-9)
    assert final_late.twist.v_mps == pytest.approx(final_in_order.twist.v_mps, abs=1e-9)


def test_a_pose_older_than_the_replay_window_is_dropped_and_counted() -> None:
    config = EstimationConfig()
    estimator = StateEstimator(config, DriveConfig(), RobotConfig())
    drive(2.0, body=lambda t: (0.1, 0.0), lio_available=lambda t: t < 0.5, estimator=estimator)
    before = estimator.estimate(2.0)
    # Newer than the last LIO pose (0.4 s), but older than the wheel odometry by more than the window.
    assert estimator.add_lio_pose(2.0 - 2 * config.replay_window_s, Pose2D(0.0, 0.0, 0.0)) is False
    after = estimator.estimate(2.0)
    assert after.counts.too_late_dropped == before.counts.too_late_dropped + 1
    assert after.pose == before.pose


@pytest.mark.parametrize(
    ("feed", "counter"),
    [
        (lambda e: e.add_wheel_odometry(1.1, math.nan, 0.0), "non_finite_dropped"),
        (lambda e: e.add_wheel_odometry(1.1, 0.1, math.inf), "non_finite_dropped"),
        (lambda e: e.add_wheel_odometry(math.nan, 0.1, 0.0), "non_finite_dropped"),
        (lambda e: e.add_wheel_speeds(1.1, WheelSpeeds(-math.inf, 0.1)), "non_finite_dropped"),
        (lambda e: e.add_lio_pose(1.1, Pose2D(math.nan, 0.0, 0.0)), "non_finite_dropped"),
        (lambda e: e.add_lio_pose(1.1, Pose2D(0.0, 0.0, math.inf)), "non_finite_dropped"),
        (lambda e: e.add_lio_pose(math.inf, Pose2D(0.0, 0.0, 0.0)), "non_finite_dropped"),
        (
            lambda e: e.add_lio_pose(1.1, Pose2D(0.0, 0.0, 0.0), np.full((3, 3), math.nan)),
            "bad_covariance_dropped",
        ),
        (lambda e: e.add_lio_pose(1.1, Pose2D(0.0, 0.0, 0.0), np.eye(2)), "bad_covariance_dropped"),
        (lambda e: e.add_lio_pose(1.1, Pose2D(0.0, 0.0, 0.0), -np.eye(3)), "bad_covariance_dropped"),
        (
            lambda e: e.add_lio_pose(1.1, Pose2D(0.0, 0.0, 0.0), [[1, 2, 0], [0, 1, 0], [0, 0, 1]]),
            "bad_covariance_dropped",
        ),
        (lambda e: e.add_wheel_odometry(0.5, 0.1, 0.0), "backwards_dropped"),
        (lambda e: e.add_wheel_odometry(1.0, 0.1, 0.0), "backwards_dropped"),
        (lambda e: e.add_lio_pose(0.9, Pose2D(0.0, 0.0, 0.0)), "backwards_dropped"),
        (lambda e: e.add_wheel_odometry(1.1, 5.0, 0.0), "implausible_wheel_dropped"),
        (lambda e: e.add_wheel_speeds(1.1, WheelSpeeds(-100.0, 100.0)), "implausible_wheel_dropped"),
    ],
)
def test_bad_input_is_dropped_and_counted(feed: Callable[[StateEstimator], bool], counter: str) -> None:
    estimator = StateEstimator(EstimationConfig(), DriveConfig(), RobotConfig())
    drive(1.0, body=lambda t: (0.1, 0.0), estimator=estimator)
    before = estimator.estimate(1.0)
    assert feed(estimator) is False
    after = estimator.estimate(1.0)
    assert getattr(after.counts, counter) == getattr(before.counts, counter) + 1
    others = {f.name for f in dataclasses.fields(after.counts)} - {counter}
    assert all(getattr(after.counts, name) == getattr(before.counts, name) for name in others)
    assert after.pose == before.pose and after.twist == before.twist
    assert np.all(np.isfinite(after.covariance))
    # The filter goes on normally after the bad input.
    assert estimator.add_wheel_odometry(1.2, 0.1, 0.0)
    assert estimator.add_lio_pose(1.2, before.pose)


def test_all_zero_lio_covariance_is_floored_not_trusted_blindly() -> None:
    estimator = StateEstimator(EstimationConfig(), DriveConfig(), RobotConfig())
    assert estimator.add_lio_pose(0.0, Pose2D(0.0, 0.0, 0.0), np.zeros((3, 3)))
    covariance = estimator.estimate(0.0).pose_covariance
    assert np.all(np.diag(covariance) > 0.0)


def test_estimate_does_not_change_the_filter_and_rejects_a_non_finite_stamp() -> None:
    estimator = StateEstimator(EstimationConfig(), DriveConfig(), RobotConfig())
    drive(1.0, body=lambda t: (0.2, 0.0), estimator=estimator)
    ahead = estimator.estimate(1.5)
    assert ahead.pose.x > estimator.estimate(1.0).pose.x  # predicted forward at v = 0.2
    assert estimator.estimate(1.5).pose == ahead.pose
    assert estimator.estimate(0.2).stamp_s == 1.0  # the newest state, not a smoothed past one
    with pytest.raises(ValueError, match="finite stamp"):
        estimator.estimate(math.nan)


def test_update_cost_is_reported() -> None:
    """Information only (no timed assertion): microseconds per measurement and per estimate()."""
    estimator = StateEstimator(EstimationConfig(), DriveConfig(), RobotConfig())
    updates = 2000
    started = time.perf_counter()
    for i in range(updates):
        estimator.add_wheel_odometry(i * 0.02, 0.2, 0.1)
        if i % 5 == 0:
            estimator.add_lio_pose(i * 0.02, Pose2D(0.2 * i * 0.02, 0.0, 0.0))
    fused = time.perf_counter() - started
    started = time.perf_counter()
    for i in range(updates):
        estimator.estimate(updates * 0.02 + i * 0.001)
    estimated = time.perf_counter() - started
    counts = estimator.counts
    assert counts.wheel_fused == updates
    print(
        f"\nper measurement {1e6 * fused / (updates * 1.2):.0f} us, "
        f"per estimate() {1e6 * estimated / updates:.0f} us (shared CPU, information only)"
    )
