"""The detector leaves: fire on their signals, latch, reset, ignore samples from before a reset."""

from __future__ import annotations

import py_trees
from py_trees.common import Status

from m4bt.behaviours.detection import (
    ControllerAbortedDetector,
    ImpassableDetector,
    NoPathTwiceDetector,
    RetryLoopDetector,
    SpinDetector,
    StuckDetector,
)
from m4bt.behaviours.signals import NavigationAbort, Odometry, StampedPlan, VelocityCommand
from m4bt.types import Pose2D, ReasonCode, Twist2D
from tests.behaviours.fakes import Rig, found_plan, no_path, tick

BB = py_trees.blackboard.Blackboard


def odometry(rig: Rig, x: float = 0.0, v: float = 0.0, w: float = 0.0) -> None:
    BB.set("/odometry", Odometry(rig.clock.now(), Pose2D(x, 0.0, 0.0), Twist2D(v, w)))


def plan(rig: Rig, found: bool, max_cost: int = 0, goal: tuple[float, float] = (5.0, 0.0)) -> None:
    result = found_plan([[0, 0], [5, 0]], max_cost=max_cost) if found else no_path()
    BB.set("/plan", StampedPlan(rig.clock.now(), (0.0, 0.0), goal, result))


def test_spin_detector_fires_latches_and_resets(rig: Rig) -> None:
    leaf = SpinDetector("Spin", context=rig.context)
    statuses = []
    for _ in range(25):  # 2.5 s spinning on the spot, one sample per tick
        odometry(rig, v=0.0, w=0.8)
        statuses.append(tick(leaf))
        rig.clock.advance(0.1)
    assert statuses[-1] == Status.SUCCESS and Status.FAILURE in statuses
    assert leaf.reason == ReasonCode.SPIN and BB.get("/switch_reason") == ReasonCode.SPIN
    odometry(rig, v=0.3, w=0.0)
    assert tick(leaf) == Status.SUCCESS  # latched
    BB.set("/detector_reset_s", rig.clock.now())
    assert tick(leaf) == Status.FAILURE  # reset; the current sample is not newer than the reset
    assert ("detector_fired", {"node": "Spin", "reason": "SPIN"}) in rig.events


def test_spin_detector_counts_each_sample_once(rig: Rig) -> None:
    leaf = SpinDetector("Spin", context=rig.context)
    odometry(rig, v=0.0, w=0.8)
    for _ in range(40):  # the same sample, ticked again and again while time passes
        tick(leaf)
        rig.clock.advance(0.1)
    assert tick(leaf) == Status.FAILURE


def test_stuck_detector(rig: Rig) -> None:
    BB.set("/goal", (5.0, 0.0))
    leaf = StuckDetector("Stuck", context=rig.context)
    for _ in range(100):
        odometry(rig, x=1.0)
        assert tick(leaf) == Status.FAILURE
        rig.clock.advance(0.1)
    odometry(rig, x=1.05)
    assert tick(leaf) == Status.SUCCESS and leaf.reason == ReasonCode.STUCK


def test_stuck_detector_does_not_count_a_robot_told_to_stand_still(rig: Rig) -> None:
    """While the latest /cmd_vel is zero (the controller holds the robot until its first costmap)
    the window starts afresh; once it is commanded to move and makes no progress, it fires."""
    BB.set("/goal", (5.0, 0.0))
    leaf = StuckDetector("Stuck", context=rig.context)
    BB.set("/cmd_vel", VelocityCommand(rig.clock.now(), Twist2D(0.0, 0.0)))
    for _ in range(150):
        odometry(rig, x=1.0)
        assert tick(leaf) == Status.FAILURE
        rig.clock.advance(0.1)
    BB.set("/cmd_vel", VelocityCommand(rig.clock.now(), Twist2D(0.3, 0.0)))
    for _ in range(100):
        odometry(rig, x=1.0)
        assert tick(leaf) == Status.FAILURE  # the window has only just started
        rig.clock.advance(0.1)
    odometry(rig, x=1.0)
    assert tick(leaf) == Status.SUCCESS and leaf.reason == ReasonCode.STUCK


def test_no_path_twice_detector(rig: Rig) -> None:
    leaf = NoPathTwiceDetector("NoPathTwice", context=rig.context)
    plan(rig, found=False)
    assert tick(leaf) == Status.FAILURE
    assert tick(leaf) == Status.FAILURE  # same result seen again: not a second one
    rig.clock.advance(0.2)
    plan(rig, found=False)
    assert tick(leaf) == Status.SUCCESS and BB.get("/switch_reason") == ReasonCode.NO_PATH


def test_no_path_results_from_before_a_reset_do_not_count(rig: Rig) -> None:
    leaf = NoPathTwiceDetector("NoPathTwice", context=rig.context)
    plan(rig, found=False)
    tick(leaf)
    rig.clock.advance(0.2)
    BB.set("/detector_reset_s", rig.clock.now())
    rig.clock.advance(0.2)
    plan(rig, found=False)
    assert tick(leaf) == Status.FAILURE  # the first failure was before the reset


def test_retry_loop_detector_counts_all_navigation_aborts(rig: Rig) -> None:
    leaf = RetryLoopDetector("RetryLoop", context=rig.context)
    BB.set("/nav_abort", NavigationAbort(rig.clock.now(), ReasonCode.NO_PATH))
    assert tick(leaf) == Status.FAILURE
    rig.clock.advance(15.0)
    BB.set("/nav_abort", NavigationAbort(rig.clock.now(), ReasonCode.CONTROLLER_ABORTED))
    assert tick(leaf) == Status.SUCCESS and leaf.reason == ReasonCode.RETRY_LOOP


def test_impassable_detector_asks_the_mode_selector(rig: Rig) -> None:
    BB.set("/goal", (5.0, 0.0))
    leaf = ImpassableDetector("Impassable", context=rig.context)
    plan(rig, found=True, max_cost=80)
    assert tick(leaf) == Status.FAILURE
    rig.clock.advance(0.2)
    plan(rig, found=True, max_cost=90, goal=(1.0, 1.0))
    assert tick(leaf) == Status.FAILURE  # a plan for another goal
    rig.clock.advance(0.2)
    plan(rig, found=True, max_cost=81)
    assert tick(leaf) == Status.SUCCESS and leaf.reason == ReasonCode.IMPASSABLE


def test_controller_aborted_detector_fires_at_once_on_a_controller_abort_only(rig: Rig) -> None:
    leaf = ControllerAbortedDetector("ControllerAborted", context=rig.context)
    assert tick(leaf) == Status.FAILURE
    BB.set("/nav_abort", NavigationAbort(rig.clock.now(), ReasonCode.NO_PATH))
    assert tick(leaf) == Status.FAILURE
    rig.clock.advance(0.1)
    BB.set("/nav_abort", NavigationAbort(rig.clock.now(), ReasonCode.CONTROLLER_ABORTED))
    assert tick(leaf) == Status.SUCCESS and leaf.reason == ReasonCode.CONTROLLER_ABORTED


def test_detector_thresholds_follow_the_config() -> None:
    from m4bt.config import DetectorConfig, M4Config
    from tests.behaviours.fakes import make_rig

    rig = make_rig(M4Config(detectors=DetectorConfig(no_path_count=3)))
    leaf = NoPathTwiceDetector("NoPathTwice", context=rig.context)
    for expected in (Status.FAILURE, Status.FAILURE, Status.SUCCESS):
        plan(rig, found=False)
        assert tick(leaf) == expected
        rig.clock.advance(0.2)
