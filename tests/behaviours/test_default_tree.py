"""Every branch of the default mission tree, with the harness (scripted leaves, manual clock)."""

from __future__ import annotations

from collections.abc import Mapping
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import py_trees
import pytest
from py_trees.behaviour import Behaviour
from py_trees.common import ParallelPolicy, Status

from m4bt import testing
from m4bt.behaviours.services import Services
from m4bt.behaviours.signals import Odometry
from m4bt.executive.runner import MissionOutcome
from m4bt.testing import FAILURE, RUNNING, SUCCESS, Script, ScriptedLeaf, TreeHarness, script, step
from m4bt.tree import LeafRequest
from m4bt.types import ZERO_TWIST, ControlOutput, ControlStatus, Mode, Pose2D, ReasonCode
from tests.behaviours.fakes import (
    FakeController,
    FakeModeSelector,
    FakePerception,
    FakePlanner,
    FakeRobot,
    found_plan,
    no_path,
)

TREE = Path(__file__).parents[2] / "trees" / "default.yaml"
DETECTORS = ["Spin", "Stuck", "NoPathTwice", "RetryLoop", "Impassable", "ControllerAborted", "AerialCheaper"]
ONE_GOAL = {"/goals": ((2.0, 0.0),)}


def scripts(**overrides: Script) -> dict[str, Any]:
    """Substitutions for every leaf: driving along without reaching the goal, unless overridden."""
    baseline: dict[str, Script] = {
        "ReadOdometry": script(SUCCESS),
        "UpdatePerception": script(RUNNING),
        "AllGoalsReached": script(FAILURE),
        "NextGoal": script(SUCCESS),
        **{name: script(FAILURE) for name in DETECTORS},
        "ComputeGroundPath": script(SUCCESS),
        "FollowPath": script(RUNNING),
        "GoalReached": script(FAILURE),
        "RecoveryAllowed": script(FAILURE),
        "ClearCostmapAroundRobot": script(SUCCESS),
        "BackUp": script(RUNNING, SUCCESS),
        "TurnToGoal": script(RUNNING, SUCCESS),
        "StopRobot": script(SUCCESS),
        "ToAerial": script(RUNNING, SUCCESS),
        "FlyToTarget": script(RUNNING, RUNNING, SUCCESS),
        "ToGround": script(RUNNING, SUCCESS),
        "ResetDetectors": script(SUCCESS),
    }
    return {**baseline, **overrides}


def fires_on_third_tick() -> Script:
    return script(FAILURE, FAILURE, SUCCESS, then=FAILURE)


BYPASS_IN_ORDER = (
    "StopRobot:SUCCESS",
    "ToAerial:SUCCESS",
    "FlyToTarget:SUCCESS",
    "ToGround:SUCCESS",
    "ResetDetectors:SUCCESS",
    "TransformToAerial:SUCCESS",
    "GroundNavigation:RUNNING",
)


@pytest.mark.parametrize("detector", DETECTORS)
def test_each_detector_leads_into_the_aerial_subtree_and_ground_navigation_resumes(detector: str) -> None:
    tree = testing.load(TREE, substitute=scripts(**{detector: fires_on_third_tick()}), inputs=ONE_GOAL)
    tree.tick_until("TransformToAerial:SUCCESS", max_ticks=20)
    tree.tick(3)
    tree.assert_order("GroundNavigation:RUNNING", f"{detector}:FAILURE->SUCCESS", *BYPASS_IN_ORDER)
    tree.assert_order(f"{detector}:SUCCESS", "TransformToAerial:RUNNING", "FollowPath:RUNNING->INVALID")
    assert tree.status == RUNNING
    follow = tree.node("FollowPath")
    assert isinstance(follow, ScriptedLeaf) and Status.INVALID in follow.terminated
    assert follow.status == RUNNING  # following again after the bypass
    for other in DETECTORS:
        if other != detector:
            tree.assert_never(f"{other}:SUCCESS")


def test_ground_navigation_is_not_ticked_during_the_bypass() -> None:
    tree = testing.load(TREE, substitute=scripts(NoPathTwice=fires_on_third_tick()), inputs=ONE_GOAL)
    tree.tick(3)
    follow = tree.node("FollowPath")
    assert isinstance(follow, ScriptedLeaf)
    ticks_before = follow.ticks
    tree.tick_until("TransformToAerial:SUCCESS", max_ticks=20)
    assert follow.ticks == ticks_before + 1  # only the tick on which the bypass finished


def test_ground_failures_are_retried_without_ending_the_mission() -> None:
    tree = testing.load(
        TREE,
        substitute=scripts(
            ComputeGroundPath=script(
                step(FAILURE, reason=ReasonCode.NO_PATH),
                SUCCESS,
                step(FAILURE, reason=ReasonCode.NO_PATH),
                SUCCESS,
            ),
            FollowPath=script(step(FAILURE, reason=ReasonCode.CONTROLLER_ABORTED), RUNNING),
        ),
        inputs=ONE_GOAL,
    )
    tree.tick(10)
    assert tree.status == RUNNING
    tree.assert_order(
        "ComputeGroundPath:FAILURE[NO_PATH]",
        "RetryGround:RUNNING",
        "FollowPath:FAILURE[CONTROLLER_ABORTED]",
        "ComputeGroundPath:FAILURE[NO_PATH]",
    )
    tree.assert_never("TransformToAerial:*")


def test_a_failing_transform_fails_the_mission_with_transform_timeout() -> None:
    tree = testing.load(
        TREE,
        substitute=scripts(
            Stuck=fires_on_third_tick(),
            ToAerial=script(RUNNING, step(FAILURE, reason=ReasonCode.TRANSFORM_TIMEOUT)),
        ),
        inputs=ONE_GOAL,
    )
    result = tree.executive().run()
    assert (result.outcome, result.reason) == (MissionOutcome.FAILED, ReasonCode.TRANSFORM_TIMEOUT)
    assert result.node_stats[
        "/Mission/Navigate/VisitGoals/VisitGoal/NavigateToGoal/AerialBypass"
    ].statuses == {
        "SUCCESS": 2,
        "RUNNING": 1,
        "FAILURE": 1,
    }
    tree.assert_order("Stuck:SUCCESS", "ToAerial:FAILURE[TRANSFORM_TIMEOUT]", "Mission:FAILURE")
    tree.assert_never("FlyToTarget:*")


def never_done(robot: FakeRobot) -> None:
    robot.transform = lambda to_mode: Future()  # type: ignore[method-assign]


def test_the_real_transform_leaf_times_out_on_the_clock_and_fails_the_mission() -> None:
    robot = FakeRobot()
    never_done(robot)
    services = Services(robot, FakePerception(), FakePlanner(), FakeController(), FakeModeSelector())
    overrides = scripts(NoPathTwice=fires_on_third_tick())
    for real in ("StopRobot", "ToAerial"):
        del overrides[real]
    tree = testing.load(TREE, substitute=overrides, inputs=ONE_GOAL, services=services)
    result = tree.executive().run()
    assert (result.outcome, result.reason) == (MissionOutcome.FAILED, ReasonCode.TRANSFORM_TIMEOUT)
    started, failed = tree.find("ToAerial:INVALID->RUNNING")[0], tree.find("ToAerial:FAILURE")[0]
    assert failed.time_s - started.time_s == pytest.approx(10.0)  # morphology.transform_timeout_s
    assert robot.commands[-1] == ZERO_TWIST


def test_cancel_halts_the_tree_and_every_running_leaf_terminates() -> None:
    tree = testing.load(TREE, substitute=scripts(), inputs=ONE_GOAL)
    tree.tick(5)
    follow, perception = tree.node("FollowPath"), tree.node("UpdatePerception")
    assert isinstance(follow, ScriptedLeaf) and isinstance(perception, ScriptedLeaf)
    tree.halt()
    assert follow.terminated[-1] == Status.INVALID and perception.terminated[-1] == Status.INVALID
    assert all(node.status == Status.INVALID for node in tree.root.iterate())
    tree.assert_order("FollowPath:RUNNING->INVALID")


def test_executive_cancel_mid_bypass_cancels_the_mission_and_stops_the_robot() -> None:
    robot = FakeRobot()
    services = Services(robot, FakePerception(), FakePlanner(), FakeController(), FakeModeSelector())
    overrides = scripts(Spin=fires_on_third_tick(), FlyToTarget=script(RUNNING))
    tree = testing.load(TREE, substitute=overrides, inputs=ONE_GOAL, services=services)
    executive = tree.executive()

    def wait(time_s: float) -> None:
        tree.clock.set(time_s)
        if tree.find("FlyToTarget:RUNNING"):
            executive.cancel()

    executive._wait_until = wait
    result = executive.run()
    assert (result.outcome, result.reason) == (MissionOutcome.CANCELED, ReasonCode.CANCELED)
    flight = tree.node("FlyToTarget")
    assert isinstance(flight, ScriptedLeaf) and flight.terminated == [Status.INVALID]
    assert robot.commands == [ZERO_TWIST]


# --------------------------------------------------------------------------- all real leaves


@dataclass
class InstantRobot(FakeRobot):
    """Transforms and flights that finish at once; a flight puts the robot at its target."""

    def transform(self, to_mode: Mode) -> Future[bool]:
        self.current_mode = to_mode
        future: Future[bool] = Future()
        future.set_result(True)
        return future

    def fly_to(self, x: float, y: float) -> Future[bool]:
        self.current_pose = Pose2D(x, y, 0.0)
        future: Future[bool] = Future()
        future.set_result(True)
        return future


def test_real_leaves_no_path_twice_bypass_then_goal_reached() -> None:
    robot = InstantRobot()
    planner = FakePlanner(results=[no_path(), no_path(), found_plan([[2, 0], [2, 0]])])
    controller = FakeController(outputs=[ControlOutput(ZERO_TWIST, ControlStatus.SUCCEEDED)])
    services = Services(robot, FakePerception(), planner, controller, FakeModeSelector())
    tree = testing.load(TREE, inputs=ONE_GOAL, services=services)
    result = tree.executive().run()
    assert (result.outcome, result.reason) == (MissionOutcome.SUCCEEDED, ReasonCode.SUCCEEDED)
    tree.assert_order(
        "ComputeGroundPath:FAILURE[NO_PATH]",
        "ComputeGroundPath:FAILURE[NO_PATH]",
        "detector_fired:NoPathTwice",  # the leaf's own event, sent while it ticks
        "NoPathTwice:SUCCESS[NO_PATH]",
        "FlyToTarget:SUCCESS",
        "ResetDetectors:SUCCESS",
        "GroundNavigation:RUNNING",
        "/mode=ground",  # keys are sampled after each tick: this whole bypass took one tick
        "AllGoalsReached:SUCCESS",  # landed at the goal
        "Mission:SUCCESS",
    )
    assert robot.current_pose == Pose2D(2.0, 0.0, 0.0)
    assert result.duration_s < 2.0


# --------------------------------------------------------------------------- two goals


class Teleport(Behaviour):
    """Stands in for FollowPath: after ``ticks`` ticks puts the odometry at the goal and succeeds."""

    def __init__(self, request: LeafRequest, ticks: int = 3) -> None:
        super().__init__(request.node_name)
        self.needed = ticks
        self.count = 0
        self.blackboard = self.attach_blackboard_client(name=request.node_name)
        self.blackboard.register_key(key="/goal", access=py_trees.common.Access.READ)
        self.blackboard.register_key(key="/odometry", access=py_trees.common.Access.WRITE)

    def initialise(self) -> None:
        self.count = 0

    def update(self) -> Status:
        self.count += 1
        if self.count < self.needed:
            return RUNNING
        x, y = self.blackboard.get("/goal")
        self.blackboard.set("/odometry", Odometry(0.0, Pose2D(x, y, 0.0), ZERO_TWIST))
        return SUCCESS


def test_goals_are_visited_in_order_and_the_mission_succeeds() -> None:
    overrides = scripts(FollowPath=Teleport)  # type: ignore[arg-type]
    for real in ("NextGoal", "AllGoalsReached", "GoalReached"):
        del overrides[real]
    goals = ((1.0, 0.0), (1.0, 2.0), (3.0, 3.0))
    tree = testing.load(TREE, substitute=overrides, inputs={"/goals": goals})
    result = tree.executive().run()
    assert result.outcome == MissionOutcome.SUCCEEDED
    assert [e.value for e in tree.find("/goal")] == [list(goal) for goal in goals]
    assert len(tree.find("GoalReached:SUCCESS")) == 3
    assert result.node_stats["/Mission/Navigate/VisitGoals/VisitGoal/NextGoal"].ticks == 3


# --------------------------------------------------------------------------- YAML == py_trees code


def by_hand(leaf: Mapping[str, Behaviour]) -> Behaviour:
    """The default tree written in py_trees code, with the given leaves."""
    seq, sel, dec = py_trees.composites.Sequence, py_trees.composites.Selector, py_trees.decorators
    aerial_needed = sel("AerialNeeded", memory=False, children=[leaf[name] for name in DETECTORS])
    bypass_steps = ["StopRobot", "ToAerial", "FlyToTarget", "ToGround", "ResetDetectors"]
    bypass = sel(
        "AerialBypass",
        memory=True,
        children=[
            dec.Inverter("StayOnGround", aerial_needed),
            seq("TransformToAerial", memory=True, children=[leaf[name] for name in bypass_steps]),
        ],
    )
    ground = seq(
        "GroundNavigation",
        memory=False,
        children=[leaf["ComputeGroundPath"], leaf["FollowPath"], leaf["GoalReached"]],
    )
    recovery = seq(
        "GroundRecovery",
        memory=True,
        children=[
            leaf["RecoveryAllowed"],
            leaf["ClearCostmapAroundRobot"],
            dec.FailureIsSuccess("TryBackUp", leaf["BackUp"]),
            dec.FailureIsSuccess("TryTurnToGoal", leaf["TurnToGoal"]),
        ],
    )
    ground_with_recovery = sel(
        "GroundWithRecovery",
        memory=True,
        children=[ground, dec.SuccessIsFailure("RecoverThenRetry", recovery)],
    )
    navigate_to_goal = seq(
        "NavigateToGoal",
        memory=False,
        children=[bypass, dec.FailureIsRunning("RetryGround", ground_with_recovery)],
    )
    visit = seq("VisitGoal", memory=True, children=[leaf["NextGoal"], navigate_to_goal])
    navigate = sel(
        "Navigate",
        memory=False,
        children=[leaf["AllGoalsReached"], dec.SuccessIsRunning("VisitGoals", visit)],
    )
    perception = seq("Perception", memory=False, children=[leaf["ReadOdometry"], leaf["UpdatePerception"]])
    policy = ParallelPolicy.SuccessOnSelected(children=[navigate], synchronise=False)
    return py_trees.composites.Parallel("Mission", policy=policy, children=[perception, navigate])


SCENARIOS: dict[str, dict[str, Script]] = {
    "no path twice, bypass, goal reached": dict(
        NoPathTwice=fires_on_third_tick(),
        GoalReached=script(step(FAILURE, times=12), SUCCESS),
        AllGoalsReached=script(step(FAILURE, times=14), SUCCESS),
        ComputeGroundPath=script(step(FAILURE, reason=ReasonCode.NO_PATH), SUCCESS),
    ),
    "transform fails": dict(
        Impassable=fires_on_third_tick(),
        ToAerial=script(RUNNING, step(FAILURE, reason=ReasonCode.TRANSFORM_TIMEOUT)),
    ),
    "controller aborts, a recovery runs, then flight fails": dict(
        FollowPath=script(RUNNING, step(FAILURE, reason=ReasonCode.CONTROLLER_ABORTED), RUNNING),
        RecoveryAllowed=script(SUCCESS, then=FAILURE),
        ControllerAborted=script(FAILURE, FAILURE, FAILURE, FAILURE, FAILURE, FAILURE, SUCCESS),
        FlyToTarget=script(RUNNING, step(FAILURE, reason=ReasonCode.FLIGHT_FAILED)),
    ),
}


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_yaml_tree_and_hand_built_tree_give_identical_status_traces(scenario: str) -> None:
    substitutions = scripts(**SCENARIOS[scenario])
    from_yaml = testing.load(TREE, substitute=substitutions, inputs=ONE_GOAL)
    yaml_result = from_yaml.executive().run()
    leaves = {name: make.leaf(name) for name, make in substitutions.items()}
    from_code = TreeHarness(by_hand(leaves), clock=testing.ManualClock(), watched_keys=(), inputs=ONE_GOAL)
    code_result = from_code.executive().run()
    assert from_yaml.transitions() == from_code.transitions()
    assert len(from_yaml.transitions()) > 40
    assert (yaml_result.outcome, yaml_result.reason, yaml_result.ticks) == (
        code_result.outcome,
        code_result.reason,
        code_result.ticks,
    )
