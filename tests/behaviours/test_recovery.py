"""The ground recovery leaves: the budget, the clearing and the two moves, on fake services."""

from __future__ import annotations

import dataclasses
import math

import py_trees
import pytest
from py_trees.common import Status

from m4bt.behaviours.detection import SpinDetector, StuckDetector
from m4bt.behaviours.recovery import (
    SPIN_TOLERANCE_RAD,
    BackUp,
    ClearCostmapAroundRobot,
    ClearEntireCostmap,
    RecoveryAllowed,
    RecoveryState,
    Spin,
    TurnToGoal,
)
from m4bt.behaviours.signals import NavigationAbort, Odometry, VelocityCommand
from m4bt.config import M4Config, RecoveryConfig
from m4bt.types import Pose2D, ReasonCode, Twist2D
from tests.behaviours.fakes import Rig, make_rig, tick

BB = py_trees.blackboard.Blackboard


def at(rig: Rig, x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> None:
    BB.set("/odometry", Odometry(rig.clock.now(), Pose2D(x, y, yaw), Twist2D(0.0, 0.0)))


def controller_abort(rig: Rig) -> None:
    rig.clock.advance(0.1)
    BB.set("/controller_abort", NavigationAbort(rig.clock.now(), ReasonCode.CONTROLLER_ABORTED))


def test_recoveries_are_bounded_per_goal_then_the_abort_reaches_the_detectors(rig: Rig) -> None:
    BB.set("/goal", (5.0, 0.0))
    leaf = RecoveryAllowed("RecoveryAllowed", context=rig.context)
    assert tick(leaf) == Status.FAILURE  # no controller abort: nothing to recover from
    for attempt in range(1, rig.config.recovery.max_attempts + 1):
        controller_abort(rig)
        assert tick(leaf) == Status.SUCCESS and leaf.attempts == attempt
        assert tick(leaf) == Status.FAILURE  # the same abort is met once
    assert not BB.exists("/nav_abort")  # nothing passed on while the budget lasts
    controller_abort(rig)
    assert tick(leaf) == Status.FAILURE and leaf.reason is ReasonCode.CONTROLLER_ABORTED
    passed_on: NavigationAbort = BB.get("/nav_abort")
    assert passed_on.reason is ReasonCode.CONTROLLER_ABORTED and passed_on.stamp_s == rig.clock.now()
    assert [kind for kind, _ in rig.events].count("recovery_started") == rig.config.recovery.max_attempts
    BB.set("/goal", (0.0, 5.0))  # a new goal renews the budget
    controller_abort(rig)
    assert tick(leaf) == Status.SUCCESS and leaf.attempts == 1 and leaf.recoveries == 3


def test_the_time_budget_and_the_thesis_setting() -> None:
    rig = make_rig(
        dataclasses.replace(M4Config(), recovery=RecoveryConfig(max_attempts=5, time_budget_s=10.0))
    )
    BB.set("/goal", (5.0, 0.0))
    leaf = RecoveryAllowed("RecoveryAllowed", context=rig.context)
    controller_abort(rig)
    assert tick(leaf) == Status.SUCCESS
    rig.clock.advance(10.5)
    controller_abort(rig)
    assert tick(leaf) == Status.FAILURE  # past the budget from the first recovery
    thesis = make_rig(dataclasses.replace(M4Config(), recovery=RecoveryConfig(max_attempts=0)))
    BB.set("/goal", (5.0, 0.0))
    leaf = RecoveryAllowed("RecoveryAllowed", context=thesis.context)
    controller_abort(thesis)
    assert tick(leaf) == Status.FAILURE and BB.get("/nav_abort").reason is ReasonCode.CONTROLLER_ABORTED


def test_a_detector_reset_renews_the_budget(rig: Rig) -> None:
    BB.set("/goal", (5.0, 0.0))
    leaf = RecoveryAllowed("RecoveryAllowed", context=rig.context)
    for _ in range(rig.config.recovery.max_attempts):
        controller_abort(rig)
        tick(leaf)
    rig.clock.advance(0.1)
    BB.set("/detector_reset_s", rig.clock.now())
    controller_abort(rig)
    assert tick(leaf) == Status.SUCCESS and leaf.attempts == 1


def test_clearing_forgets_the_map_round_the_robot(rig: Rig) -> None:
    leaf = ClearCostmapAroundRobot("Clear", context=rig.context)
    assert tick(leaf) == Status.RUNNING  # no odometry yet
    at(rig, 1.0, 2.0)
    assert tick(leaf) == Status.SUCCESS
    assert rig.perception.cleared == [(1.0, 2.0, rig.config.recovery.clear_radius_m)]


def test_back_up_reverses_the_distance_and_stops(rig: Rig) -> None:
    leaf = BackUp("BackUp", context=rig.context)
    at(rig)
    assert tick(leaf) == Status.RUNNING
    assert rig.robot.commands[-1] == Twist2D(-rig.config.recovery.backup_speed_mps, 0.0)
    assert BB.get("/cmd_vel").twist.v_mps < 0
    at(rig, -0.2)
    assert tick(leaf) == Status.RUNNING
    at(rig, -0.31)
    assert tick(leaf) == Status.SUCCESS and rig.robot.commands[-1] == Twist2D(0.0, 0.0)


def test_back_up_shortens_to_what_the_footprint_allows_or_fails(rig: Rig) -> None:
    rig.controller.safe_up_to_m = 0.1
    leaf = BackUp("BackUp", context=rig.context)
    at(rig)
    assert tick(leaf) == Status.RUNNING
    assert [forward for forward, _ in rig.controller.safety_checks] == [-0.3, -0.15, -0.075]
    at(rig, -0.08)
    assert tick(leaf) == Status.SUCCESS
    rig.controller.safe_up_to_m = 0.0
    blocked = BackUp("Blocked", context=rig.context)
    assert tick(blocked) == Status.RUNNING  # stands, in case the ground behind is yet to be seen
    assert rig.robot.commands[-1] == Twist2D(0.0, 0.0)
    rig.clock.advance(rig.config.recovery.observe_wait_s / 2)
    assert tick(blocked) == Status.RUNNING
    rig.controller.safe_up_to_m = 0.3  # seen at last: the move starts from where the robot stands
    assert tick(blocked) == Status.RUNNING and rig.robot.commands[-1].v_mps < 0
    still_blocked = BackUp("StillBlocked", context=rig.context)
    rig.controller.safe_up_to_m = 0.0
    assert tick(still_blocked) == Status.RUNNING
    rig.clock.advance(rig.config.recovery.observe_wait_s)
    assert tick(still_blocked) == Status.FAILURE and rig.robot.commands[-1] == Twist2D(0.0, 0.0)


def test_back_up_times_out_and_stops(rig: Rig) -> None:
    leaf = BackUp("BackUp", context=rig.context)
    at(rig)
    tick(leaf)
    rig.clock.advance(rig.config.recovery.motion_timeout_s + 0.1)
    assert tick(leaf) == Status.FAILURE and rig.robot.commands[-1] == Twist2D(0.0, 0.0)


def test_clearing_the_entire_costmap_forgets_every_cell(rig: Rig) -> None:
    leaf = ClearEntireCostmap("ClearAll", context=rig.context)
    assert tick(leaf) == Status.SUCCESS
    [(x, y, radius_m)] = rig.perception.cleared
    grid = rig.perception.grid
    rows, cols = grid.shape
    for corner_x, corner_y in [(0, 0), (cols, 0), (0, rows), (cols, rows)]:  # cell corners, in cells
        corner = (
            grid.origin_x_m + corner_x * grid.resolution_m,
            grid.origin_y_m + corner_y * grid.resolution_m,
        )
        assert math.dist((x, y), corner) <= radius_m
    assert isinstance(BB.get("/recovery"), RecoveryState)


def test_back_up_takes_its_speed_and_time_allowance_as_parameters(rig: Rig) -> None:
    leaf = BackUp("BackUp", context=rig.context, params={"speed_mps": 0.05, "time_allowance_s": 2.0})
    at(rig)
    assert tick(leaf) == Status.RUNNING and rig.robot.commands[-1] == Twist2D(-0.05, 0.0)
    rig.clock.advance(2.1)
    assert tick(leaf) == Status.FAILURE and rig.robot.commands[-1] == Twist2D(0.0, 0.0)


@pytest.mark.parametrize("angle", [math.pi / 2, -2.0 * math.pi])
def test_spin_turns_on_the_spot_by_its_angle_across_the_yaw_wrap(rig: Rig, angle: float) -> None:
    leaf = Spin("Spin", context=rig.context, params={"angle_rad": angle})
    yaw = 3.0  # the turn crosses +-pi
    at(rig, yaw=yaw)
    assert tick(leaf) == Status.RUNNING
    assert rig.controller.safety_checks == [(0.0, angle)]
    steps = 12
    for step in range(1, steps):
        command = rig.robot.commands[-1]
        assert command.v_mps == 0.0 and math.copysign(1.0, command.w_rad_s) == math.copysign(1.0, angle)
        at(rig, yaw=math.remainder(yaw + angle * step / steps, math.tau))
        assert tick(leaf) == Status.RUNNING
    at(rig, yaw=math.remainder(yaw + angle - math.copysign(SPIN_TOLERANCE_RAD / 2, angle), math.tau))
    assert tick(leaf) == Status.SUCCESS and rig.robot.commands[-1] == Twist2D(0.0, 0.0)


def test_spin_that_the_footprint_cannot_make_fails_standing(rig: Rig) -> None:
    rig.controller.safe_turn_up_to_rad = 1.0
    leaf = Spin("Spin", context=rig.context)  # Nav2's default: a quarter turn
    at(rig)
    assert tick(leaf) == Status.RUNNING and rig.robot.commands[-1] == Twist2D(0.0, 0.0)
    rig.clock.advance(rig.config.recovery.observe_wait_s)
    assert tick(leaf) == Status.FAILURE and rig.robot.commands[-1] == Twist2D(0.0, 0.0)


@pytest.mark.parametrize("goal", [(0.0, 5.0), (0.0, -5.0)])
def test_turn_to_goal_turns_the_short_way_and_ends_facing_it(rig: Rig, goal: tuple[float, float]) -> None:
    BB.set("/goal", goal)
    leaf = TurnToGoal("Turn", context=rig.context)
    at(rig)
    assert tick(leaf) == Status.RUNNING
    command = rig.robot.commands[-1]
    assert command.v_mps == 0.0 and math.copysign(1.0, command.w_rad_s) == math.copysign(1.0, goal[1])
    assert rig.controller.safety_checks == [(0.0, pytest.approx(math.copysign(math.pi / 2, goal[1])))]
    at(rig, yaw=math.copysign(math.pi / 2 - 0.1, goal[1]))
    assert tick(leaf) == Status.SUCCESS


def test_recovery_moves_restart_the_stuck_window(rig: Rig) -> None:
    BB.set("/goal", (5.0, 0.0))
    stuck = StuckDetector("Stuck", context=rig.context)
    for _ in range(95):  # 9.5 s standing still
        rig.clock.advance(0.1)
        at(rig)
        assert tick(stuck) == Status.FAILURE
    BB.set("/recovery", RecoveryState(rig.clock.now(), 1))
    for _ in range(60):  # 6 s more: the window restarted with the recovery
        rig.clock.advance(0.1)
        at(rig)
        assert tick(stuck) == Status.FAILURE
    for _ in range(50):
        rig.clock.advance(0.1)
        at(rig)
        tick(stuck)
    assert stuck.status == Status.SUCCESS and stuck.reason is ReasonCode.STUCK


def test_the_spin_detector_reads_the_command(rig: Rig) -> None:
    spin = SpinDetector("Spin", context=rig.context)
    for _ in range(40):  # 4 s turning on the spot as commanded
        rig.clock.advance(0.1)
        BB.set("/cmd_vel", VelocityCommand(rig.clock.now(), Twist2D(0.0, 0.8)))
        BB.set("/odometry", Odometry(rig.clock.now(), Pose2D(0.0, 0.0, 0.0), Twist2D(0.0, 0.8)))
        assert tick(spin) == Status.FAILURE
    for _ in range(40):  # the same yaw with the command at rest: the body spins by itself
        rig.clock.advance(0.1)
        BB.set("/cmd_vel", VelocityCommand(rig.clock.now(), Twist2D(0.0, 0.0)))
        BB.set("/odometry", Odometry(rig.clock.now(), Pose2D(0.0, 0.0, 0.0), Twist2D(0.0, 0.8)))
        tick(spin)
    assert spin.status == Status.SUCCESS and spin.reason is ReasonCode.SPIN
