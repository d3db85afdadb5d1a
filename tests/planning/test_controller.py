"""LocalController: following paths in a small kinematic simulation, limits, aborts, bad input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from m4bt.config import ControllerConfig, DriveConfig, M4Config, RobotConfig
from m4bt.planning import geometry
from m4bt.planning.controller import LocalController, wheel_speed_limit_mps
from m4bt.planning.footprint import (
    footprint_clearance_m,
    footprint_hits,
    obstacle_mask,
)
from m4bt.planning.geometry import closest_point
from m4bt.planning.shape import Footprint, label_radius_m
from m4bt.types import ControlOutput, ControlStatus, CostGrid, Pose2D, ReasonCode, Twist2D

CONTROLLER = ControllerConfig()
DRIVE = DriveConfig()
ROBOT = RobotConfig()
DT_S = 1.0 / CONTROLLER.rate_hz


def open_floor() -> CostGrid:
    return CostGrid(np.zeros((100, 100), dtype=np.int8), 0.1, -5.0, -5.0)


def drive(
    controller: LocalController, grid: CostGrid, path: np.ndarray, pose: Pose2D, max_steps: int = 1500
) -> tuple[ControlOutput, Pose2D, np.ndarray]:
    """Unicycle that tracks every command exactly; returns the last output, pose and the trajectory
    (N, 3) of x, y, yaw."""
    velocity = Twist2D(0.0, 0.0)
    trajectory = []
    for step in range(max_steps):
        output = controller.compute(pose, velocity, path, grid, step * DT_S)
        if output.status is not ControlStatus.RUNNING:
            break
        v, w = output.twist.v_mps, output.twist.w_rad_s
        mid_yaw = pose.yaw + w * DT_S / 2
        pose = Pose2D(
            pose.x + v * DT_S * math.cos(mid_yaw), pose.y + v * DT_S * math.sin(mid_yaw), pose.yaw + w * DT_S
        )
        velocity = output.twist
        trajectory.append((pose.x, pose.y, pose.yaw))
    return output, pose, np.array(trajectory).reshape(-1, 3)


def test_speed_is_clamped_to_the_motor_no_load_speed() -> None:
    controller = LocalController(CONTROLLER, DRIVE)
    expected = 30.0 * 2 * math.pi * 0.076 / 60
    assert wheel_speed_limit_mps(DRIVE, ROBOT) == pytest.approx(expected)
    assert controller.max_speed_mps == pytest.approx(expected)
    assert controller.max_speed_mps < CONTROLLER.max_speed_mps
    faster = LocalController(CONTROLLER, dataclasses.replace(DRIVE, motor_max_rpm=200.0))
    assert faster.max_speed_mps == CONTROLLER.max_speed_mps


@pytest.mark.parametrize("start_yaw", [0.0, math.pi / 2, math.pi])
def test_follows_a_bent_path_to_the_goal(start_yaw: float) -> None:
    controller = LocalController(CONTROLLER, DRIVE)
    path = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [0.0, 3.5]])
    output, pose, trajectory = drive(controller, open_floor(), path, Pose2D(0.0, 0.0, start_yaw))
    assert output.status is ControlStatus.SUCCEEDED
    assert pose.distance_to(0.0, 3.5) <= CONTROLLER.goal_tolerance_m
    assert max(closest_point(path, p[:2])[2] for p in trajectory) < 0.2


def test_every_command_is_within_the_drive_limits() -> None:
    controller = LocalController(CONTROLLER, DRIVE)
    grid = open_floor()
    path = np.array([[0.0, 0.0], [2.0, 1.0]])
    limit = wheel_speed_limit_mps(DRIVE, ROBOT)
    window = (CONTROLLER.max_accel_mps2 * DT_S, CONTROLLER.max_yaw_accel_rad_s2 * DT_S)
    for v_now, w_now in [(0.0, 0.0), (0.23, 0.0), (0.1, 0.5), (0.0, -1.0), (0.5, 0.5), (0.1, 0.9)]:
        twist = controller.compute(Pose2D(0.0, 0.0, 2.0), Twist2D(v_now, w_now), path, grid, 0.0).twist
        assert abs(twist.v_mps) + abs(twist.w_rad_s) * ROBOT.track_width_m / 2 <= limit + 1e-12
        assert abs(twist.w_rad_s) <= CONTROLLER.max_yaw_rate_rad_s
        if abs(v_now) + abs(w_now) * ROBOT.track_width_m / 2 <= limit:
            assert abs(twist.v_mps - v_now) <= window[0] + 1e-12
            assert abs(twist.w_rad_s - w_now) <= window[1] + 1e-12


def obstacle_centres(grid: CostGrid) -> np.ndarray:
    """World x, y (m) of the obstacle estimate's cells of the whole grid (as the controller sees them)."""
    mask = obstacle_mask(grid.data >= 100, grid.resolution_m, label_radius_m(M4Config()))
    rows, cols = np.nonzero(mask)
    return np.stack([cols + 0.5, rows + 0.5], axis=1) * grid.resolution_m + [grid.origin_x_m, grid.origin_y_m]


def hits_along(grid: CostGrid, poses: np.ndarray, padding_m: float = 0.0) -> np.ndarray:
    """Obstacle cells inside the robot's rectangle (with ``padding_m``) at each pose (x, y, yaw)."""
    footprint = dataclasses.replace(Footprint.from_config(M4Config()), padding_m=padding_m)
    return footprint_hits(footprint, poses[:, 0], poses[:, 1], poses[:, 2], obstacle_centres(grid))


def test_keeps_the_footprint_off_an_obstacle_beside_the_path() -> None:
    grid = open_floor()
    grid.data[45:49, 60:70] = 100  # y in [-0.5, -0.1), x in [1.0, 2.0)
    path = np.array([[0.0, 0.0], [1.0, 0.15], [2.0, 0.15], [3.5, 0.0]])
    output, _, trajectory = drive(LocalController(CONTROLLER, DRIVE), grid, path, Pose2D(0.0, 0.0, 0.0))
    assert output.status is ControlStatus.SUCCEEDED
    assert hits_along(grid, trajectory, CONTROLLER.footprint_padding_m).max() == 0
    # It does pass the block: the rectangle comes within 0.2 m of the obstacle estimate there.
    beside = trajectory[(trajectory[:, 0] > 1.2) & (trajectory[:, 0] < 1.8)]
    assert hits_along(grid, beside, 0.2).max() > 0


def test_drives_out_when_the_footprint_overlaps_a_lethal_line() -> None:
    """A one-cell lethal line under the rear of the robot (a costmap that is not the labels' kind
    keeps such lines as obstacles): it drives out and never holds more of it than before."""
    grid = open_floor()
    grid.data[:, 40] = 100  # x in [-1.0, -0.9)
    controller = LocalController(CONTROLLER, DRIVE)
    path = np.array([[-0.85, 0.0], [2.0, 0.0]])
    start = Pose2D(-0.85, 0.0, 0.0)
    assert hits_along(grid, np.array([[start.x, start.y, start.yaw]]))[0] > 0
    output, _pose, trajectory = drive(controller, grid, path, start)
    assert output.status is ControlStatus.SUCCEEDED
    assert np.all(np.diff(hits_along(grid, trajectory, CONTROLLER.footprint_padding_m)) <= 0)


def test_a_robot_boxed_in_on_all_sides_aborts_at_rest() -> None:
    """Obstacles all round, closer than the rectangle's corners: no arc, no turn on the spot, no
    reverse is safe; the robot creeps to the hole's edge, stands, and the progress checker aborts
    (it never moves into them)."""
    grid = CostGrid(np.full((100, 100), 100, dtype=np.int8), 0.1, -5.0, -5.0)
    grid.data[47:53, 47:53] = 0  # a 0.6 m x 0.6 m hole round the robot
    controller = LocalController(CONTROLLER, DRIVE)
    path = np.array([[0.0, 0.0], [3.0, 0.0]])
    output, _pose, trajectory = drive(controller, grid, path, Pose2D(0.0, 0.0, 0.0), max_steps=400)
    assert (output.status, output.reason) == (ControlStatus.ABORTED, ReasonCode.CONTROLLER_ABORTED)
    assert output.detail.startswith("no progress: ")
    assert len(trajectory) == 0 or hits_along(grid, trajectory).max() == 0


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_a_goal_behind_the_robot_turns_it_on_the_spot_first(side: float) -> None:
    controller = LocalController(CONTROLLER, DRIVE)
    path = np.array([[0.0, 0.0], [-0.5, 0.05 * side], [-3.0, 0.2 * side]])
    first = controller.compute(Pose2D(0.0, 0.0, 0.0), Twist2D(0.0, 0.0), path, open_floor(), 0.0)
    assert first.twist.v_mps == 0.0 and first.twist.w_rad_s * side > 0
    output, _pose, trajectory = drive(controller, open_floor(), path, Pose2D(0.0, 0.0, 0.0))
    assert output.status is ControlStatus.SUCCEEDED
    turning = (
        np.abs(np.angle(np.exp(1j * trajectory[:, 2]))) < math.pi - CONTROLLER.rotate_to_heading_angle_rad
    )
    first_leg = trajectory[: int(np.argmax(~turning))]
    assert np.hypot(first_leg[:, 0], first_leg[:, 1]).max() < 0.02  # it turned where it stood


def test_braking_is_always_possible_when_no_arc_is_safe() -> None:
    """Driving at full speed towards a wall across the path: when every arc would hit it, the
    controller brakes (a valid trajectory of its own) rather than aborting while moving."""
    grid = open_floor()
    grid.data[:, 55:58] = 100  # x in [0.5, 0.8)
    controller = LocalController(CONTROLLER, DRIVE)
    path = np.array([[0.0, 0.0], [3.0, 0.0]])
    v_now = controller.max_speed_mps
    out = controller.compute(Pose2D(0.1, 0.0, 0.0), Twist2D(v_now, 0.0), path, grid, 0.0)
    assert out.status is ControlStatus.RUNNING
    assert 0.0 <= out.twist.v_mps < v_now


def test_slows_down_near_obstacles() -> None:
    grid = open_floor()
    grid.data[51:54, :] = 100  # y in [0.1, 0.4): the rectangle's side is 0.1 m away at y = -0.265
    controller = LocalController(CONTROLLER, DRIVE)
    path = np.array([[0.0, -0.35], [4.0, -0.35]])
    pose = Pose2D(0.0, -0.35, 0.0)
    v = 0.0
    for step in range(40):
        v = controller.compute(pose, Twist2D(v, 0.0), path, grid, step * DT_S).twist.v_mps
    clearance = footprint_clearance_m(controller.footprint, pose.x, pose.y, pose.yaw, obstacle_centres(grid))
    limit = max(CONTROLLER.slowdown_min_speed_mps, controller.max_speed_mps * clearance / 0.4)
    assert clearance < CONTROLLER.slowdown_distance_m
    assert v == pytest.approx(limit, abs=CONTROLLER.max_accel_mps2 * DT_S)
    assert v < controller.max_speed_mps


def test_backs_up_a_short_distance_when_nothing_forward_is_safe() -> None:
    """In a corridor too narrow to turn in, 1.4 cm short of a line across it with the path leading
    into it: no arc and no turn is safe, so it reverses, at most ``backup_distance_m`` before it
    moves on, never touching anything, and finally aborts."""
    grid = open_floor()
    grid.data[:, 53] = 100  # a bare line at x in [0.3, 0.4): an obstacle of its own
    grid.data[:49, :] = 100  # y < -0.1: the obstacle estimate from three cells in
    grid.data[51:, :] = 100  # y >= 0.1
    controller = LocalController(CONTROLLER, DRIVE)
    path = np.array([[0.06, 0.0], [3.0, 0.0]])
    start = Pose2D(0.06, 0.0, 0.0)  # the padded front at 0.336 m, the line's centres at 0.35 m
    first = controller.compute(start, Twist2D(0.0, 0.0), path, grid, 0.0)
    assert first.status is ControlStatus.RUNNING and first.twist.v_mps < 0.0 and first.twist.w_rad_s == 0.0
    output, _pose, trajectory = drive(controller, grid, path, start, max_steps=2000)
    assert (output.status, output.reason) == (ControlStatus.ABORTED, ReasonCode.CONTROLLER_ABORTED)
    assert trajectory[:, 0].min() > 0.06 - CONTROLLER.backup_distance_m - 0.01
    assert hits_along(grid, trajectory, CONTROLLER.footprint_padding_m).max() == 0


def test_a_wall_across_the_path_ends_in_controller_aborted() -> None:
    grid = open_floor()
    grid.data[:, 70:72] = 100  # x in [2.0, 2.2)
    path = np.array([[0.0, 0.0], [4.0, 0.0]])
    output, pose, trajectory = drive(
        LocalController(CONTROLLER, DRIVE), grid, path, Pose2D(0.0, 0.0, 0.0), max_steps=4000
    )
    assert output.status is ControlStatus.ABORTED
    assert output.reason is ReasonCode.CONTROLLER_ABORTED
    assert output.twist == Twist2D(0.0, 0.0)
    assert pose.x < 2.0 - Footprint.from_config(M4Config()).length_m / 2
    assert hits_along(grid, trajectory).max() == 0


def test_progress_checker_aborts_when_the_robot_does_not_move() -> None:
    controller = LocalController(CONTROLLER, DRIVE)
    grid = open_floor()
    path = np.array([[0.0, 0.0], [3.0, 0.0]])
    pose = Pose2D(0.0, 0.0, 0.0)
    for now_s in np.arange(0.0, CONTROLLER.progress_timeout_s, 1.0):
        assert (
            controller.compute(pose, Twist2D(0.0, 0.0), path, grid, float(now_s)).status
            is ControlStatus.RUNNING
        )
    stalled = controller.compute(pose, Twist2D(0.0, 0.0), path, grid, CONTROLLER.progress_timeout_s + 0.5)
    assert (stalled.status, stalled.reason) == (ControlStatus.ABORTED, ReasonCode.CONTROLLER_ABORTED)
    assert stalled.detail == (
        f"no progress: within {CONTROLLER.progress_radius_m:g} m and "
        f"{math.degrees(CONTROLLER.progress_angle_rad):.0f} deg for {CONTROLLER.progress_timeout_s:g} s"
    )
    controller.reset()
    fresh = controller.compute(pose, Twist2D(0.0, 0.0), path, grid, CONTROLLER.progress_timeout_s + 1.0)
    assert fresh.status is ControlStatus.RUNNING


def test_turning_on_the_spot_counts_as_progress() -> None:
    """Like Nav2's pose progress checker: a turn of more than progress_angle_rad restarts the
    window, so a robot turning round onto a new route is not aborted; a smaller one does not."""
    controller = LocalController(CONTROLLER, DRIVE)
    grid = open_floor()
    path = np.array([[0.0, 0.0], [3.0, 0.0]])
    still = Twist2D(0.0, 0.0)
    timeout_s, angle = CONTROLLER.progress_timeout_s, CONTROLLER.progress_angle_rad
    assert controller.compute(Pose2D(0.0, 0.0, 0.0), still, path, grid, 0.0).status is ControlStatus.RUNNING
    nudged = Pose2D(0.0, 0.0, 0.5 * angle)
    assert controller.compute(nudged, still, path, grid, timeout_s - 1.0).status is ControlStatus.RUNNING
    assert controller.compute(nudged, still, path, grid, timeout_s + 0.5).status is ControlStatus.ABORTED
    controller.reset()
    assert controller.compute(Pose2D(0.0, 0.0, 0.0), still, path, grid, 0.0).status is ControlStatus.RUNNING
    turned = Pose2D(0.0, 0.0, angle + 0.1)
    assert controller.compute(turned, still, path, grid, timeout_s - 0.5).status is ControlStatus.RUNNING
    assert controller.compute(turned, still, path, grid, timeout_s + 2.0).status is ControlStatus.RUNNING
    assert controller.compute(turned, still, path, grid, 2.0 * timeout_s).status is ControlStatus.ABORTED


def test_goal_within_tolerance_succeeds_with_a_one_point_path() -> None:
    controller = LocalController(CONTROLLER, DRIVE)
    output = controller.compute(
        Pose2D(1.0, 1.0, 0.0), Twist2D(0.0, 0.0), np.array([[1.1, 1.1]]), open_floor(), 0.0
    )
    assert output.status is ControlStatus.SUCCEEDED
    assert output.twist == Twist2D(0.0, 0.0)
    far = controller.compute(
        Pose2D(0.0, 0.0, 0.0), Twist2D(0.0, 0.0), np.array([[1.0, 0.0]]), open_floor(), 0.0
    )
    assert far.status is ControlStatus.RUNNING and far.twist.v_mps > 0


@pytest.mark.parametrize(
    "path",
    [np.zeros((0, 2)), np.zeros((3,)), np.array([[0.0, math.nan], [1.0, 1.0]]), [[0.0, 0.0, 0.0]]],
)
def test_empty_or_malformed_path_aborts_with_a_reason(path: object) -> None:
    output = LocalController(CONTROLLER, DRIVE).compute(
        Pose2D(0.0, 0.0, 0.0), Twist2D(0.0, 0.0), path, open_floor(), 0.0
    )  # type: ignore[arg-type]
    assert output == ControlOutput(
        Twist2D(0.0, 0.0), ControlStatus.ABORTED, ReasonCode.NO_PATH, "the path is empty or not finite"
    )


def test_non_finite_pose_or_velocity() -> None:
    controller = LocalController(CONTROLLER, DRIVE)
    path = np.array([[0.0, 0.0], [3.0, 0.0]])
    lost = controller.compute(Pose2D(math.nan, 0.0, 0.0), Twist2D(0.0, 0.0), path, open_floor(), 0.0)
    assert (lost.status, lost.reason) == (ControlStatus.ABORTED, ReasonCode.CONTROLLER_ABORTED)
    assert lost.detail == "the pose or the time is not finite"
    noisy = controller.compute(Pose2D(0.0, 0.0, 0.0), Twist2D(math.nan, math.inf), path, open_floor(), 0.0)
    assert noisy.status is ControlStatus.RUNNING
    assert 0.0 <= noisy.twist.v_mps <= CONTROLLER.max_accel_mps2 * DT_S + 1e-12


def test_robot_off_the_map_reads_unknown_ground() -> None:
    grid = CostGrid(np.zeros((20, 20), dtype=np.int8), 0.1, 0.0, 0.0)
    output = LocalController(CONTROLLER, DRIVE).compute(
        Pose2D(-1.0, -1.0, 0.0), Twist2D(0.0, 0.0), np.array([[-1.0, -1.0], [1.0, 1.0]]), grid, 0.0
    )
    assert output.status is ControlStatus.RUNNING


def test_at_a_corner_the_robot_turns_into_the_next_leg_of_the_path() -> None:
    """The alignment critic aims along the path (0.3 m on), not at the lookahead point 2 m on:
    headed at the far point, the robot turns into the leg it is on at once."""
    path = np.array([[0.0, 0.0], [0.31, -0.89], [0.95, -1.61], [3.0, -1.8]])
    far_bearing = math.atan2(-1.61, 0.95)  # -1.04 rad, about the heading towards the lookahead point
    controller = LocalController(CONTROLLER, DRIVE)
    output = controller.compute(Pose2D(0.0, 0.0, far_bearing), Twist2D(0.0, 0.0), path, open_floor(), 0.0)
    assert output.status is ControlStatus.RUNNING
    window_w = CONTROLLER.max_yaw_accel_rad_s2 / CONTROLLER.rate_hz
    # As hard as it can towards the leg's heading, -1.24 rad (the old aim turned by 0.005 rad/s).
    assert output.twist.w_rad_s == pytest.approx(-window_w)


def test_a_robot_on_an_unobserved_map_is_held_at_rest() -> None:
    """Before the perception's first costmap (every cell round the robot unknown) the controller
    commands zero and keeps RUNNING; once cells round it are observed it drives."""
    controller = LocalController(CONTROLLER, DRIVE)
    blind = CostGrid(np.full((100, 100), -1, dtype=np.int8), 0.1, -5.0, -5.0)
    path = np.array([[0.0, 0.0], [3.0, 0.0]])
    held = controller.compute(Pose2D(0.0, 0.0, 0.0), Twist2D(0.2, 0.0), path, blind, 0.0)
    assert held == ControlOutput(Twist2D(0.0, 0.0), ControlStatus.RUNNING)
    seen = np.full((100, 100), -1, dtype=np.int8)
    seen[45:55, 50:60] = 0  # the floor just ahead observed
    moving = controller.compute(
        Pose2D(0.0, 0.0, 0.0), Twist2D(0.2, 0.0), path, CostGrid(seen, 0.1, -5.0, -5.0), 0.1
    )
    assert moving.status is ControlStatus.RUNNING and moving.twist.v_mps > 0.0


def test_the_hold_before_the_first_map_does_not_count_against_the_progress_checker() -> None:
    """The first costmap of a mission with a long warm-up comes 10 s after the start (the ROS
    test mission's: 20 updates at 0.5 s). Held that long, the robot was aborted by the progress
    checker the moment the map came. It is not: its window starts when the robot may move."""
    controller = LocalController(CONTROLLER, DRIVE)
    blind = CostGrid(np.full((100, 100), -1, dtype=np.int8), 0.1, -5.0, -5.0)
    path = np.array([[0.0, 0.0], [3.0, 0.0]])
    pose, still = Pose2D(0.0, 0.0, 0.0), Twist2D(0.0, 0.0)
    for step in range(int(1.5 * CONTROLLER.progress_timeout_s / DT_S)):
        held = controller.compute(pose, still, path, blind, step * DT_S)
        assert held == ControlOutput(Twist2D(0.0, 0.0), ControlStatus.RUNNING)
    seen = CostGrid(np.zeros((100, 100), dtype=np.int8), 0.1, -5.0, -5.0)
    first = controller.compute(pose, still, path, seen, 1.5 * CONTROLLER.progress_timeout_s)
    assert first.status is ControlStatus.RUNNING and first.twist.v_mps > 0.0


def gap_between_walls(gap_m: float) -> tuple[CostGrid, np.ndarray]:
    """A thin wall across x in [2.0, 2.08) with a gap of ``gap_m`` centred on y = 2.0, as the
    perception maps it: at 0.04 m, cost 100 within 0.22 m of the wall (the network's lethal cells
    lie inside the labels' 0.285 m edge) and 50 up to that edge; at 0.1 m, the highest fine cost
    of each cell (the costmap's max-pooling), with the fine costs as its ``detail``. Also the
    wall's true points (K, 2)."""
    fine_res, cells = 0.04, 100
    centres = (np.arange(cells) + 0.5) * fine_res
    xs, ys = np.meshgrid(centres, centres)
    half = gap_m / 2.0
    wall_y = np.clip(ys, None, 2.0 - half) * (ys < 2.0) + np.clip(ys, 2.0 + half, None) * (ys >= 2.0)
    distance = np.hypot(np.clip(xs, 2.0, 2.08) - xs, wall_y - ys)
    fine = np.where(distance <= 0.22, 100, np.where(distance <= 0.285, 50, 0)).astype(np.int8)
    wall = distance <= 1e-9
    points = np.stack([xs[wall], ys[wall]], axis=1)
    return max_pooled(fine), points


def max_pooled(fine: np.ndarray) -> CostGrid:
    """The 0.1 m costmap of a 4 m square of 0.04 m costs as the perception builds it: each coarse
    cell the highest seen fine cost it overlaps (unseen, -1, where all of them are unseen), with
    the fine costs as its ``detail``."""
    coarse = np.zeros((40, 40), dtype=np.int8)
    for row in range(40):
        for col in range(40):
            r0, r1 = math.floor(row * 2.5), math.ceil((row + 1) * 2.5)
            c0, c1 = math.floor(col * 2.5), math.ceil((col + 1) * 2.5)
            block = fine[r0:r1, c0:c1]
            coarse[row, col] = -1 if (block == -1).all() else block[block >= 0].max()
    return CostGrid(coarse, 0.1, 0.0, 0.0, detail=CostGrid(fine, 0.04, 0.0, 0.0))


@pytest.mark.parametrize("detail", [True, False], ids=["fine detail", "0.1 m costmap only"])
def test_drives_through_a_gap_0_22_m_wider_than_the_robot(detail: bool) -> None:
    """A 0.75 m gap (0.22 m wider than the robot), 0.065 m to spare on each side of the padded
    rectangle: the robot drives straight through on the obstacle estimate of the fine detail and
    of the 0.1 m costmap alone, and its rectangle never meets the true wall."""
    grid, wall = gap_between_walls(0.75)
    config = dataclasses.replace(M4Config().planner, lethal_cost=81)
    controller = LocalController(CONTROLLER, DRIVE, config)
    path = np.array([[1.0, 2.0], [3.5, 2.0]])
    grid = grid if detail else dataclasses.replace(grid, detail=None)
    output, _pose, trajectory = drive(controller, grid, path, Pose2D(1.0, 2.0, 0.0))
    assert output.status is ControlStatus.SUCCEEDED
    bare = Footprint.from_config(M4Config())
    bare = dataclasses.replace(bare, padding_m=0.0)
    assert footprint_hits(bare, trajectory[:, 0], trajectory[:, 1], trajectory[:, 2], wall).max() == 0


def test_a_recovery_move_goes_only_over_ground_the_map_has_seen() -> None:
    """After ClearCostmapAroundRobot the ground round the robot is unseen: a back-up planned on
    that map would reverse blind (into a box, in generated world 11 of the missions bench)."""
    controller = LocalController(CONTROLLER, DRIVE)
    pose = Pose2D(0.0, 0.0, 0.0)
    data = np.zeros((100, 100), dtype=np.int8)
    data[40:60, 40:47] = -1  # behind the robot (x -1.0 .. -0.3 m): cleared, not seen again yet
    grid = CostGrid(data, 0.1, -5.0, -5.0)
    assert not controller.motion_is_safe(pose, grid, -0.3, 0.0)
    assert controller.motion_is_safe(pose, grid, 0.3, 0.0)  # ahead was seen: free
    assert controller.motion_is_safe(pose, open_floor(), -0.3, 0.0)
    # The footprint's corners sweep the unseen cells in a turn on the spot (0.37 m reach).
    data[40:60, 40:47] = 0
    data[40:60, 43:47] = -1
    assert not controller.motion_is_safe(pose, CostGrid(data, 0.1, -5.0, -5.0), 0.0, math.pi / 2)
    assert controller.motion_is_safe(pose, CostGrid(data, 0.1, -5.0, -5.0), 0.2, 0.0)


def test_a_recovery_move_on_a_map_cleared_under_the_robot_too_stays_where_the_robot_stands() -> None:
    """Cleared all round, the ground under the robot unseen as well (the next scan has not marked
    it yet), and a wall 0.3 m behind it: the footprint holds as many unseen cells after a reverse
    as before, yet the reverse reaches ground nobody has seen (the world's wall, in generated world
    2 of the missions bench). Only a move within what it stands on is safe."""
    controller = LocalController(CONTROLLER, DRIVE)
    pose = Pose2D(0.0, 0.0, 0.0)
    data = np.zeros((100, 100), dtype=np.int8)
    data[:, 42] = 100  # a wall at x in [-0.8, -0.7) ...
    data[40:60, 40:60] = -1  # ... forgotten with the rest within 1 m of the robot
    grid = CostGrid(data, 0.1, -5.0, -5.0)
    assert not controller.motion_is_safe(pose, grid, -0.3, 0.0)
    assert not controller.motion_is_safe(pose, grid, 0.0, math.pi / 2)  # the corners reach beyond
    assert controller.motion_is_safe(pose, grid, 0.0, 0.0)


def test_a_path_that_leaves_the_robot_s_cell_with_a_straight_step_is_driven() -> None:
    """A grid planner's path from the robot's cell: one straight step north, then the diagonal,
    replanned every step from the cell the robot is in, with the robot heading between the two
    (1 rad). The robot must drive off along it at once, not stand turning by hundredths of a
    radian (every forward arc ending off the straight step cost more than standing)."""
    controller = LocalController(CONTROLLER, DRIVE)
    grid = open_floor()
    pose, velocity = Pose2D(0.05, 0.05, 1.0), Twist2D(0.0, 0.0)
    for step in range(200):  # 10 s
        cell = np.floor(np.array([pose.x, pose.y]) / 0.1) * 0.1 + 0.05
        diagonal = cell + np.array([0.0, 0.1]) + np.arange(30)[:, None] * 0.1
        path = np.vstack([cell, diagonal])
        output = controller.compute(pose, velocity, path, grid, step * DT_S)
        assert output.status is ControlStatus.RUNNING
        v, w = output.twist.v_mps, output.twist.w_rad_s
        pose = Pose2D(
            pose.x + v * DT_S * math.cos(pose.yaw),
            pose.y + v * DT_S * math.sin(pose.yaw),
            pose.yaw + w * DT_S,
        )
        velocity = output.twist
    assert math.hypot(pose.x - 0.05, pose.y - 0.05) > 1.0


def test_projection_onto_the_path_agrees_with_the_closest_point_of_each_query() -> None:
    """``geometry.project_onto`` (the critics' many ends at once) gives each query the position
    along the polyline and the distance that ``geometry.closest_point`` gives it alone."""
    rng = np.random.default_rng(3)
    steps = np.column_stack([rng.uniform(0.05, 0.3, 12), rng.normal(0.0, 0.3, 12)])
    points = np.cumsum(steps, axis=0)  # a path that goes on in x never crosses itself
    along = geometry.arc_lengths(points)
    queries = rng.normal(0.0, 1.0, (40, 2)) + points.mean(axis=0)
    progress, distance = geometry.project_onto(points, queries, along)
    for query, position, off in zip(queries, progress, distance, strict=True):
        segment, closest, expected = geometry.closest_point(points, query)
        assert off == pytest.approx(expected, abs=1e-9)
        assert position == pytest.approx(along[segment] + math.dist(points[segment], closest), abs=1e-9)
    single, single_distance = geometry.project_onto(points[:1], queries[:3], along[:1])
    assert np.all(single == 0.0) and single_distance == pytest.approx(np.hypot(*(queries[:3] - points[0]).T))


def test_a_robot_settling_from_a_turn_looks_beyond_its_window_before_it_aborts() -> None:
    """At rest but for a slow right turn, with a speck of obstacle under its front right (the map
    changed under it), a line just beyond its right side and another just behind it: every arc of
    the window round the measured velocity turns right, keeps the speck and sweeps the line, and
    braking keeps the speck too. Straight on is safe, so it drives out instead of aborting."""
    grid = open_floor()
    grid.data[51, 51] = 100  # the speck, x and y in [0.1, 0.2)
    grid.data[46, 45:60] = 100  # y in [-0.4, -0.3): 4.5 cm beyond the padded right side
    grid.data[40:60, 46] = 100  # x in [-0.4, -0.3): 4.5 cm behind the padded rear
    controller = LocalController(CONTROLLER, DRIVE)
    path = np.array([[0.0, 0.0], [3.0, 0.0]])
    start = Pose2D(0.0, 0.0, 0.0)
    assert hits_along(grid, np.array([[start.x, start.y, start.yaw]]))[0] == 1
    first = controller.compute(start, Twist2D(0.0, -0.15), path, grid, 0.0)
    assert first.status is ControlStatus.RUNNING and first.twist.v_mps > 0.0
    output, _pose, trajectory = drive(controller, grid, path, start)
    assert output.status is ControlStatus.SUCCEEDED
    assert hits_along(grid, trajectory, CONTROLLER.footprint_padding_m).max() <= 1


def test_a_wall_whose_own_cells_are_unseen_is_not_swept_by_a_turn_on_the_spot() -> None:
    """A wall along the robot (its face at y = 2.0 m) that the map knows only by the band in front
    of it (at 0.04 m: cost 100 within 0.22 m of the face, 50 up to the labels' 0.285 m edge), while
    the wall, the 0.06 m of floor before it and all behind it are unseen (generated world 14 of the
    missions bench, its north wall). The seen band is thinner than the labels' radius, so no seen
    cell is the wall: the estimate puts it in the unseen cells the band implies. The robot stands
    0.36 m from the face, less than its corners' 0.368 m, and its path leads back the way it came:
    it must not turn on the spot there (it did, its corners sweeping over the wall, with no
    obstacle in the estimate)."""
    fine_res, cells = 0.04, 100
    centres = (np.arange(cells) + 0.5) * fine_res
    distance = np.broadcast_to(2.0 - centres[:, None], (cells, cells))
    fine = np.where(distance <= 0.06, -1, np.where(distance <= 0.22, 100, np.where(distance <= 0.285, 50, 0)))
    grid = max_pooled(fine.astype(np.int8))
    controller = LocalController(CONTROLLER, DRIVE, dataclasses.replace(M4Config().planner, lethal_cost=81))
    path = np.array([[2.0, 1.64], [0.5, 1.64]])
    _output, _pose, trajectory = drive(controller, grid, path, Pose2D(2.0, 1.64, 0.0), max_steps=600)
    bare = Footprint.from_config(M4Config())
    corners = np.array(
        [[sx * bare.length_m / 2.0, sy * bare.width_m / 2.0] for sx in (-1, 1) for sy in (-1, 1)]
    )
    yaw = trajectory[:, 2][:, None]
    corner_y = trajectory[:, 1][:, None] + np.sin(yaw) * corners[:, 0] + np.cos(yaw) * corners[:, 1]
    assert len(trajectory) > 0 and corner_y.max() < 2.0  # no corner ever reached the wall
