"""Leaves of perception, goal iteration and ground navigation, against fake services."""

from __future__ import annotations

import math

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from m4bt.behaviours.base import LeafContextError
from m4bt.behaviours.navigation import (
    AllGoalsReached,
    ComputeGroundPath,
    FollowPath,
    GoalReached,
    NextGoal,
    ReadOdometry,
    StopRobot,
    UpdatePerception,
)
from m4bt.behaviours.services import LeafContext
from m4bt.behaviours.signals import NavigationAbort, Odometry, StampedPlan
from m4bt.clock import ManualClock
from m4bt.types import ZERO_TWIST, ControlOutput, ControlStatus, Mode, Pose2D, ReasonCode, Twist2D
from tests.behaviours.fakes import Rig, found_plan, no_path, scan, tick

BB = py_trees.blackboard.Blackboard


def put_odometry(rig: Rig, x: float = 0.0, y: float = 0.0) -> None:
    BB.set("/odometry", Odometry(rig.clock.now(), Pose2D(x, y, 0.0), ZERO_TWIST))


def test_read_odometry_stamps_the_robot_state(rig: Rig) -> None:
    rig.robot.current_pose = Pose2D(1.0, 2.0, 0.5)
    rig.robot.current_velocity = Twist2D(0.2, 0.1)
    rig.clock.set(3.0)
    leaf = ReadOdometry("ReadOdometry", context=rig.context)
    assert tick(leaf) == Status.SUCCESS
    assert BB.get("/odometry") == Odometry(3.0, Pose2D(1.0, 2.0, 0.5), Twist2D(0.2, 0.1))


def test_read_odometry_drops_non_finite_samples(rig: Rig) -> None:
    leaf = ReadOdometry("ReadOdometry", context=rig.context)
    rig.robot.current_pose = Pose2D(math.nan, 0.0, 0.0)
    assert tick(leaf) == Status.RUNNING  # nothing valid yet
    assert "/odometry" not in BB.storage
    rig.robot.current_pose = Pose2D(1.0, 0.0, 0.0)
    assert tick(leaf) == Status.SUCCESS
    rig.robot.current_velocity = Twist2D(math.inf, 0.0)
    rig.clock.advance(0.1)
    assert tick(leaf) == Status.SUCCESS  # the previous sample stands
    assert BB.get("/odometry").stamp_s == 0.0
    assert leaf.dropped == 2
    assert [kind for kind, _ in rig.events] == ["dropped_odometry", "dropped_odometry"]


def test_update_perception_fuses_scans_and_drops_bad_ones(rig: Rig) -> None:
    rig.perception.reject_points_below = 5
    rig.robot.scans = [scan(1.0), scan(2.0, points=2), scan(3.0)]
    leaf = UpdatePerception("UpdatePerception", context=rig.context)
    assert tick(leaf) == Status.RUNNING  # job started (the inline executor finishes it at once)
    assert tick(leaf) == Status.SUCCESS and BB.get("/map_stamp") == 1.0
    assert tick(leaf) == Status.RUNNING  # the bad scan was rejected: dropped, not fatal
    assert tick(leaf) == Status.SUCCESS and BB.get("/map_stamp") == 3.0
    assert tick(leaf) == Status.RUNNING  # no scan waiting
    assert rig.perception.fused == [1.0, 3.0]
    assert (leaf.fused, leaf.dropped) == (2, 1)
    assert rig.events[0][0] == "dropped_scan"


def test_leaf_without_services_says_so() -> None:
    leaf = UpdatePerception("UpdatePerception", context=LeafContext(clock=ManualClock()))
    with pytest.raises(LeafContextError, match="has none"):
        tick(leaf)
    with pytest.raises(LeafContextError, match="without a LeafContext"):
        tick(StopRobot("StopRobot"))


def plan_leaf(rig: Rig) -> ComputeGroundPath:
    return ComputeGroundPath("ComputeGroundPath", context=rig.context)


def test_compute_ground_path_waits_then_keeps_the_path_between_replans(rig: Rig) -> None:
    leaf = plan_leaf(rig)
    assert tick(leaf) == Status.RUNNING  # no goal yet
    BB.set("/goal", (1.0, 0.0))
    put_odometry(rig)
    assert tick(leaf) == Status.RUNNING  # request sent
    assert rig.planner.calls == [((0.0, 0.0), (1.0, 0.0))]
    assert tick(leaf) == Status.SUCCESS
    plan = BB.get("/plan")
    assert isinstance(plan, StampedPlan) and plan.goal_xy == (1.0, 0.0) and plan.result.found
    np.testing.assert_array_equal(BB.get("/path"), [[0, 0], [1, 0]])
    # 5 Hz: ticks 0.1 s apart send a new request every second tick
    for _ in range(6):
        rig.clock.advance(0.1)
        assert tick(leaf) == Status.SUCCESS
    assert len(rig.planner.calls) == 4


def test_compute_ground_path_fails_with_the_planner_reason_and_records_an_abort(rig: Rig) -> None:
    rig.planner.results = [found_plan([[0, 0], [1, 0]]), no_path()]
    leaf = plan_leaf(rig)
    BB.set("/goal", (1.0, 0.0))
    put_odometry(rig)
    tick(leaf)
    assert tick(leaf) == Status.SUCCESS
    rig.clock.advance(0.2)
    assert tick(leaf) == Status.SUCCESS  # replan sent
    rig.clock.advance(0.1)
    assert tick(leaf) == Status.FAILURE and leaf.reason == ReasonCode.NO_PATH
    assert BB.get("/nav_abort") == NavigationAbort(pytest.approx(0.3), ReasonCode.NO_PATH)
    assert not BB.get("/plan").result.found
    assert leaf.no_path_count == 1
    leaf.initialise()  # re-started by its parent: waits for the next plan, the old path is gone
    assert tick(leaf) == Status.RUNNING


def test_compute_ground_path_ignores_a_result_for_an_old_goal(rig: Rig) -> None:
    leaf = plan_leaf(rig)
    BB.set("/goal", (1.0, 0.0))
    put_odometry(rig)
    tick(leaf)
    BB.set("/goal", (2.0, 0.0))
    assert tick(leaf) == Status.RUNNING  # the result for (1, 0) is dropped
    assert "/plan" not in BB.storage
    rig.clock.advance(0.2)
    tick(leaf)
    assert tick(leaf) == Status.SUCCESS and BB.get("/plan").goal_xy == (2.0, 0.0)


def test_compute_ground_path_halt_cancels_the_search(rig: Rig) -> None:
    leaf = plan_leaf(rig)
    BB.set("/goal", (1.0, 0.0))
    put_odometry(rig)
    tick(leaf)
    leaf.stop(Status.INVALID)
    assert leaf.worker.idle and leaf.worker.poll() is None
    assert tick(leaf) == Status.RUNNING  # no result from the cancelled search


def test_compute_ground_path_raises_planner_errors(rig: Rig) -> None:
    def broken(*args: object) -> None:
        raise RuntimeError("planner bug")

    rig.planner.plan = broken  # type: ignore[method-assign]
    leaf = plan_leaf(rig)
    BB.set("/goal", (1.0, 0.0))
    put_odometry(rig)
    tick(leaf)
    with pytest.raises(RuntimeError, match="planner bug"):
        tick(leaf)


def follow_leaf(rig: Rig) -> FollowPath:
    BB.set("/path", np.array([[0.0, 0.0], [1.0, 0.0]]))
    put_odometry(rig)
    return FollowPath("FollowPath", context=rig.context)


def test_follow_path_sends_the_controller_command(rig: Rig) -> None:
    leaf = follow_leaf(rig)
    assert tick(leaf) == Status.RUNNING
    assert rig.controller.resets == 1
    assert rig.robot.commands == [Twist2D(0.3, 0.0)]


def test_follow_path_steps_at_most_at_the_controller_rate(rig: Rig) -> None:
    leaf = follow_leaf(rig)
    for _ in range(10):  # 100 Hz ticks, 20 Hz controller
        tick(leaf)
        rig.clock.advance(0.01)
    assert rig.controller.steps == pytest.approx([0.0, 0.05])


def test_follow_path_succeeds_and_stops(rig: Rig) -> None:
    rig.controller.outputs = [ControlOutput(ZERO_TWIST, ControlStatus.SUCCEEDED)]
    leaf = follow_leaf(rig)
    assert tick(leaf) == Status.SUCCESS
    assert rig.robot.commands[-1] == ZERO_TWIST


def test_follow_path_abort_records_a_navigation_abort(rig: Rig) -> None:
    rig.controller.outputs = [
        ControlOutput(Twist2D(0.3, 0.0), ControlStatus.RUNNING),
        ControlOutput(ZERO_TWIST, ControlStatus.ABORTED, ReasonCode.CONTROLLER_ABORTED, "boxed in"),
    ]
    leaf = follow_leaf(rig)
    assert tick(leaf) == Status.RUNNING
    rig.clock.advance(0.1)
    assert tick(leaf) == Status.FAILURE and leaf.reason == ReasonCode.CONTROLLER_ABORTED
    assert BB.get("/nav_abort") == NavigationAbort(0.1, ReasonCode.CONTROLLER_ABORTED)
    assert rig.robot.commands[-1] == ZERO_TWIST
    kind, detail = rig.events[-1]
    assert kind == "controller_aborted"
    assert (detail["reason"], detail["detail"]) == ("CONTROLLER_ABORTED", "boxed in")


def test_follow_path_halt_stops_the_robot(rig: Rig) -> None:
    leaf = follow_leaf(rig)
    tick(leaf)
    leaf.stop(Status.INVALID)
    assert rig.robot.commands == [Twist2D(0.3, 0.0), ZERO_TWIST]


def test_follow_path_without_a_path_waits(rig: Rig) -> None:
    put_odometry(rig)
    leaf = FollowPath("FollowPath", context=rig.context)
    assert tick(leaf) == Status.RUNNING
    assert rig.controller.steps == []


def test_stop_robot(rig: Rig) -> None:
    assert tick(StopRobot("StopRobot", context=rig.context)) == Status.SUCCESS
    assert rig.robot.commands == [ZERO_TWIST]


def test_next_goal_pops_goals_and_keeps_the_last(rig: Rig) -> None:
    BB.set("/goals", ((1.0, 0.0), (2.0, 1.0)))
    leaf = NextGoal("NextGoal", context=rig.context)
    assert tick(leaf) == Status.SUCCESS and BB.get("/goal") == (1.0, 0.0)
    assert BB.get("/goals") == ((2.0, 1.0),)
    assert tick(leaf) == Status.SUCCESS and BB.get("/goal") == (2.0, 1.0)
    assert tick(leaf) == Status.SUCCESS and BB.get("/goal") == (2.0, 1.0)
    assert BB.get("/goals") == ()


def test_next_goal_fails_without_any_goal(rig: Rig) -> None:
    BB.set("/goals", ())
    assert tick(NextGoal("NextGoal", context=rig.context)) == Status.FAILURE


def test_goal_reached_uses_the_goal_tolerance(rig: Rig) -> None:
    leaf = GoalReached("GoalReached", context=rig.context)
    assert tick(leaf) == Status.FAILURE  # nothing known yet
    BB.set("/goal", (1.0, 0.0))
    put_odometry(rig, x=0.7)
    assert tick(leaf) == Status.FAILURE
    put_odometry(rig, x=0.8)  # 0.2 m < 0.25 m
    assert tick(leaf) == Status.SUCCESS


def test_all_goals_reached_needs_an_empty_queue_and_the_last_goal(rig: Rig) -> None:
    leaf = AllGoalsReached("AllGoalsReached", context=rig.context)
    BB.set("/goals", ((3.0, 0.0),))
    BB.set("/goal", (1.0, 0.0))
    put_odometry(rig, x=1.0)
    assert tick(leaf) == Status.FAILURE
    BB.set("/goals", ())
    assert tick(leaf) == Status.SUCCESS
    put_odometry(rig, x=0.0)
    assert tick(leaf) == Status.FAILURE


def test_all_goals_reached_waits_for_the_transform_back_to_ground(rig: Rig) -> None:
    leaf = AllGoalsReached("AllGoalsReached", context=rig.context)
    BB.set("/goals", ())
    BB.set("/goal", (1.0, 0.0))
    put_odometry(rig, x=1.0)
    BB.set("/mode", Mode.AERIAL)  # landed at the goal, still folded for flight
    assert tick(leaf) == Status.FAILURE
    BB.set("/mode", Mode.GROUND)
    assert tick(leaf) == Status.SUCCESS


def test_built_directly_a_leaf_takes_its_default_ports_and_rejects_unknown_ones(rig: Rig) -> None:
    leaf = FollowPath("FollowPath", context=rig.context)
    assert leaf.ports == {
        "path": "/path",
        "odometry": "/odometry",
        "abort": "/nav_abort",
        "command": "/cmd_vel",
    }
    remapped = FollowPath("F", ports={"path": "/other/path"}, context=rig.context)
    assert remapped.key("path") == "/other/path"
    with pytest.raises(TypeError, match="unknown ports"):
        FollowPath("F", ports={"paht": "/x"}, context=rig.context)
    with pytest.raises(TypeError, match="unknown parameters"):
        FollowPath("F", params={"speed": 1}, context=rig.context)
