"""Leaves of the perception branch, goal iteration and ground navigation.

Each leaf reads its ports, calls one service and writes the result; the numerical work
is in the services. Long service calls (a scan fusion, an A* search) run in a
:class:`~m4bt.behaviours.worker.Worker` and the leaf returns RUNNING meanwhile.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from py_trees.common import Status

from m4bt.behaviours.base import Leaf, behaviour
from m4bt.behaviours.signals import NavigationAbort, Odometry, Point2D, StampedPlan, VelocityCommand
from m4bt.behaviours.worker import Worker
from m4bt.tree.registry import PortSpec
from m4bt.types import ZERO_TWIST, ControlStatus, CostGrid, Mode, PlanResult, ReasonCode, Twist2D

ODOMETRY = PortSpec("/odometry", "the robot's latest Odometry (pose, twist, stamp)", Odometry)
GOAL = PortSpec("/goal", "the current goal (x, y) in metres, map frame", tuple)
GOALS = PortSpec("/goals", "goals not yet started, in order: a tuple of (x, y) in metres", tuple)
PLAN = PortSpec(
    "/plan", "the latest StampedPlan (planner result with its start, goal and arrival time)", StampedPlan
)
PATH = PortSpec("/path", "the path being followed: (K, 2) float64 map-frame x, y in metres", np.ndarray)
ROBOT_MODE = PortSpec("/mode", "the robot's locomotion Mode after the last transform", Mode)
ABORT = PortSpec(
    "/nav_abort", "the latest NavigationAbort (failed plan or controller abort)", NavigationAbort
)
COMMAND = PortSpec("/cmd_vel", "the latest VelocityCommand sent to the robot (stamp, twist)", VelocityCommand)


def send_command(leaf: Leaf, twist: Twist2D) -> None:
    """Send ``twist`` to the robot and write it, stamped, to the leaf's ``command`` port (the spin
    detector tells a commanded rotation from an uncommanded one by it)."""
    leaf.services.robot.send_velocity(twist)
    leaf.write("command", VelocityCommand(leaf.now(), twist))


def within_tolerance(odometry: Odometry | None, goal: Point2D | None, tolerance_m: float) -> bool:
    """True when the robot is within ``tolerance_m`` of ``goal`` (False while either is unknown)."""
    if odometry is None or goal is None:
        return False
    return odometry.pose.distance_to(goal[0], goal[1]) <= tolerance_m


@behaviour(
    "ReadOdometry",
    writes={"odometry": ODOMETRY},
)
class ReadOdometry(Leaf):
    """Copy the robot's pose and velocity to the blackboard, stamped with the clock.

    A non-finite pose or velocity is dropped and counted in ``dropped``; the previous
    odometry stays. RUNNING until a first valid sample has been written, then SUCCESS.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.dropped = 0
        self._have_sample = False

    def update(self) -> Status:
        robot = self.services.robot
        pose, twist = robot.pose(), robot.velocity()
        if pose.is_finite() and math.isfinite(twist.v_mps) and math.isfinite(twist.w_rad_s):
            self.write("odometry", Odometry(self.now(), pose, twist))
            self._have_sample = True
        else:
            self.dropped += 1
            self.emit("dropped_odometry", pose=[pose.x, pose.y, pose.yaw], twist=[twist.v_mps, twist.w_rad_s])
        return Status.SUCCESS if self._have_sample else Status.RUNNING


@behaviour(
    "UpdatePerception",
    writes={
        "map_stamp": PortSpec("/map_stamp", "stamp (s) of the newest scan fused into the costmap", float)
    },
)
class UpdatePerception(Leaf):
    """Fuse the newest scan into the map in a worker; SUCCESS on the tick the fusion finishes.

    RUNNING while a fusion runs or no scan has arrived. A scan that the perception service
    rejects (it raises) is dropped and counted in ``dropped``, and the branch goes on.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.worker: Worker[None] = Worker(self.context.executor if self.context else None)
        self.dropped = 0
        self.fused = 0
        self._frame_stamp_s = 0.0

    def update(self) -> Status:
        status = Status.RUNNING
        outcome = self.worker.poll()
        if outcome is not None:
            if outcome.ok:
                self.fused += 1
                self.write("map_stamp", self._frame_stamp_s)
                status = Status.SUCCESS
            else:
                self.dropped += 1
                self.emit("dropped_scan", stamp_s=self._frame_stamp_s, error=repr(outcome.error))
        if self.worker.idle:
            frame = self.services.robot.point_cloud()
            if frame is not None:
                self._frame_stamp_s = frame.stamp_s
                self.worker.start(self.services.perception.update, frame)
        return status

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID:
            self.worker.cancel()


@behaviour(
    "ComputeGroundPath",
    reads={"goal": GOAL, "odometry": ODOMETRY},
    writes={"plan": PLAN, "path": PATH, "abort": ABORT},
)
class ComputeGroundPath(Leaf):
    """Plan a ground path to the goal in a worker, replanning at ``planner.replan_rate_hz``.

    SUCCESS while a path to the current goal exists (replans continue in the background
    and replace it when they arrive), RUNNING while waiting for the first path to a goal.
    A result without a path is written to ``plan``, recorded as a NavigationAbort, drops
    the current path and returns FAILURE with the planner's reason (NO_PATH, ...); the
    count of such results is ``no_path_count``. Halting cancels the search in flight.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.worker: Worker[PlanResult] = Worker(self.context.executor if self.context else None)
        self.no_path_count = 0
        self._path_goal: Point2D | None = None
        self._request: tuple[Point2D, Point2D, CostGrid] | None = None
        self._last_request_s: float | None = None

    def update(self) -> Status:
        goal: Point2D | None = self.read("goal", None)
        odometry: Odometry | None = self.read("odometry", None)
        if goal is None or odometry is None:
            return Status.RUNNING
        if goal != self._path_goal:
            self._path_goal = None
        now_s = self.now()
        failure: ReasonCode | None = None
        outcome = self.worker.poll()
        if outcome is not None and self._request is not None:
            if outcome.error is not None:
                raise outcome.error
            assert outcome.value is not None
            start_xy, request_goal, grid = self._request
            if request_goal == goal:
                result = outcome.value
                searched = grid if result.grid is None else result.grid
                failure = self._take_result(StampedPlan(now_s, start_xy, request_goal, result, searched))
        if self.worker.idle and self.elapsed(self._last_request_s, 1.0 / self.config.planner.replan_rate_hz):
            start_xy = (odometry.pose.x, odometry.pose.y)
            grid = self.services.perception.costmap()
            self._request = (start_xy, goal, grid)
            self._last_request_s = now_s
            self.worker.start(self.services.planner.plan, grid, start_xy, goal)
        if failure is not None:
            return self.fail(failure)
        return Status.SUCCESS if self._path_goal == goal else Status.RUNNING

    def _take_result(self, plan: StampedPlan) -> ReasonCode | None:
        """Write an arrived result; the failure reason when it has no path."""
        self.write("plan", plan)
        if plan.result.found:
            self.write("path", plan.result.waypoints)
            self._path_goal = plan.goal_xy
            return None
        self.no_path_count += 1
        self._path_goal = None
        self.write("abort", NavigationAbort(plan.stamp_s, plan.result.reason))
        return plan.result.reason

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID:
            self.worker.cancel()
            self._request = None
            self._path_goal = None


@behaviour(
    "FollowPath",
    reads={"path": PATH, "odometry": ODOMETRY},
    writes={"abort": ABORT, "command": COMMAND},
)
class FollowPath(Leaf):
    """Follow the current path with the local controller, at most ``controller.rate_hz``.

    The controller steps on a tick when its period has passed, so the tree's tick rate
    bounds the control rate (10 Hz ticks give 10 Hz control). RUNNING while following,
    SUCCESS when the controller reports the goal reached. When the controller aborts, a
    NavigationAbort is written (for the retry-loop and controller-aborted detectors), a
    ``controller_aborted`` event records why in words (the controller's ``detail``), and the
    leaf fails with the controller's reason. The robot is stopped whenever the leaf stops.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._last_step_s: float | None = None

    def initialise(self) -> None:
        super().initialise()
        self.services.controller.reset()
        self._last_step_s = None

    def update(self) -> Status:
        path = self.read("path", None)
        odometry: Odometry | None = self.read("odometry", None)
        if path is None or odometry is None:
            return Status.RUNNING
        now_s = self.now()
        if not self.elapsed(self._last_step_s, 1.0 / self.config.controller.rate_hz):
            return Status.RUNNING
        self._last_step_s = now_s
        services = self.services
        output = services.controller.compute(
            odometry.pose, odometry.twist, np.asarray(path), services.perception.costmap(), now_s
        )
        if output.status == ControlStatus.RUNNING:
            send_command(self, output.twist)
            return Status.RUNNING
        send_command(self, ZERO_TWIST)
        if output.status == ControlStatus.SUCCEEDED:
            return Status.SUCCESS
        reason = output.reason if output.reason != ReasonCode.NONE else ReasonCode.CONTROLLER_ABORTED
        self.write("abort", NavigationAbort(now_s, reason))
        pose = odometry.pose
        self.emit("controller_aborted", reason=reason.value, detail=output.detail, xy=[pose.x, pose.y])
        return self.fail(reason)

    def terminate(self, new_status: Status) -> None:
        if self.context is not None and self.context.services is not None:
            send_command(self, ZERO_TWIST)


@behaviour("StopRobot", writes={"command": COMMAND})
class StopRobot(Leaf):
    """Command zero velocity; SUCCESS at once (the drive brings the wheels to rest)."""

    def update(self) -> Status:
        send_command(self, ZERO_TWIST)
        return Status.SUCCESS


@behaviour(
    "NextGoal",
    reads={"goals": GOALS},
    writes={"goals": GOALS, "goal": GOAL},
)
class NextGoal(Leaf):
    """Take the first of the remaining goals as the current goal; SUCCESS.

    When no goal remains the current goal stays (the robot heads for the last goal
    again); FAILURE only when there has never been a goal.
    """

    def update(self) -> Status:
        remaining: tuple[Point2D, ...] = tuple(self.read("goals", ()))
        if remaining:
            goal = remaining[0]
            self.write("goal", (float(goal[0]), float(goal[1])))
            self.write("goals", remaining[1:])
            return Status.SUCCESS
        return Status.SUCCESS if self.read("goal", None) is not None else Status.FAILURE


@behaviour(
    "GoalReached",
    reads={"goal": GOAL, "odometry": ODOMETRY},
    is_condition=True,
)
class GoalReached(Leaf):
    """SUCCESS when the robot is within ``controller.goal_tolerance_m`` of the goal, else FAILURE."""

    def update(self) -> Status:
        reached = within_tolerance(
            self.read("odometry", None), self.read("goal", None), self.config.controller.goal_tolerance_m
        )
        return Status.SUCCESS if reached else Status.FAILURE


@behaviour(
    "AllGoalsReached",
    reads={"goals": GOALS, "goal": GOAL, "odometry": ODOMETRY, "robot_mode": ROBOT_MODE},
    is_condition=True,
)
class AllGoalsReached(Leaf):
    """SUCCESS when no goal remains, the robot is within tolerance of the last one and it is on
    the ground (``/mode`` unset or ground: a bypass that landed at the goal transforms back
    before the mission ends), else FAILURE."""

    def update(self) -> Status:
        if tuple(self.read("goals", ())):
            return Status.FAILURE
        if self.read("robot_mode", Mode.GROUND) != Mode.GROUND:
            return Status.FAILURE
        reached = within_tolerance(
            self.read("odometry", None), self.read("goal", None), self.config.controller.goal_tolerance_m
        )
        return Status.SUCCESS if reached else Status.FAILURE
