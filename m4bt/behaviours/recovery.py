"""Ground recoveries: what the default tree tries after a controller abort, before it flies.

Like Nav2's recovery branch, the default tree's ``GroundRecovery`` runs cheap ground moves when
the local controller gives up: forget the map round the robot so that the next scans observe it
afresh, back up a little, turn on the spot to face the goal (the tilted LiDAR looks ahead), and
then ground navigation starts again and replans. :class:`RecoveryAllowed` keeps the budget of
``recovery.max_attempts`` recoveries within ``recovery.time_budget_s`` per goal; once it is
spent, the controller abort is passed on to ``/nav_abort``, where the ControllerAborted and
RetryLoop detectors see it (``max_attempts`` 0: at once, the thesis's behaviour).

The moves are thin: the footprint check is the controller service's
(:meth:`~m4bt.behaviours.services.ControllerService.motion_is_safe`), the clearing the
perception service's. Each move writes ``/recovery`` on every tick it runs, so that the Stuck
detector does not count a recovery as a stall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from py_trees.common import Status

from m4bt.behaviours.aerial import RESET_STAMP
from m4bt.behaviours.base import Leaf, behaviour
from m4bt.behaviours.navigation import ABORT, COMMAND, GOAL, ODOMETRY, send_command
from m4bt.behaviours.signals import NavigationAbort, Odometry, Point2D
from m4bt.tree.registry import ParamSpec, PortSpec
from m4bt.types import ZERO_TWIST, Pose2D, Twist2D

CONTROLLER_ABORT = PortSpec(
    "/controller_abort",
    "the latest NavigationAbort of the local controller, before any recovery",
    NavigationAbort,
)


@dataclass(frozen=True)
class RecoveryState:
    """A ground recovery was running at ``stamp_s`` (clock seconds); ``attempt`` counts from 1."""

    stamp_s: float
    attempt: int


RECOVERY = PortSpec(
    "/recovery", "the latest RecoveryState: a ground recovery is running (stamp, attempt)", RecoveryState
)


@behaviour(
    "RecoveryAllowed",
    reads={"controller_abort": CONTROLLER_ABORT, "goal": GOAL, "reset_stamp": RESET_STAMP},
    writes={"abort": ABORT, "recovery": RECOVERY},
    is_condition=True,
)
class RecoveryAllowed(Leaf):
    """SUCCESS when a new controller abort may be met with a ground recovery (one more attempt is
    counted); FAILURE when there is no new abort, or when the budget of ``recovery.max_attempts``
    within ``recovery.time_budget_s`` per goal is spent: the abort is then written to ``abort``
    (``/nav_abort``) for the detectors. A new goal or a detector reset renews the budget."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.attempts = 0
        """Recoveries started for the current goal."""
        self.recoveries = 0
        """Recoveries started in all."""
        self._first_s: float | None = None
        self._seen_s = -math.inf
        self._goal: Point2D | None = None
        self._reset_s = -math.inf

    def update(self) -> Status:
        goal: Point2D | None = self.read("goal", None)
        reset_s: float = self.read("reset_stamp", -math.inf)
        if goal != self._goal or reset_s > self._reset_s:
            self._goal, self._reset_s = goal, reset_s
            self.attempts, self._first_s = 0, None
        abort: NavigationAbort | None = self.read("controller_abort", None)
        if abort is None or abort.stamp_s <= self._seen_s or abort.stamp_s <= self._reset_s:
            return Status.FAILURE
        self._seen_s = abort.stamp_s
        now_s = self.now()
        budget = self.config.recovery
        in_time = self._first_s is None or now_s - self._first_s <= budget.time_budget_s
        if self.attempts < budget.max_attempts and in_time:
            self.attempts += 1
            self.recoveries += 1
            self._first_s = now_s if self._first_s is None else self._first_s
            self.write("recovery", RecoveryState(now_s, self.attempts))
            self.emit("recovery_started", attempt=self.attempts, reason=abort.reason.value)
            return Status.SUCCESS
        self.write("abort", abort)
        self.emit("recoveries_exhausted", attempts=self.attempts, reason=abort.reason.value)
        return self.fail(abort.reason)


@behaviour(
    "ClearCostmapAroundRobot",
    params={
        "radius_m": ParamSpec(
            float,
            default=0.0,
            unit="m",
            doc="forget the map within this distance; 0: recovery.clear_radius_m",
        )
    },
    reads={"odometry": ODOMETRY},
    writes={"recovery": RECOVERY},
)
class ClearCostmapAroundRobot(Leaf):
    """Forget the map round the robot (elevation map and costmap), to be observed afresh; SUCCESS
    (RUNNING until the first odometry)."""

    def update(self) -> Status:
        odometry: Odometry | None = self.read("odometry", None)
        if odometry is None:
            return Status.RUNNING
        radius_m = self.params["radius_m"] or self.config.recovery.clear_radius_m
        self.services.perception.clear_around(odometry.pose.x, odometry.pose.y, radius_m)
        self.write("recovery", RecoveryState(self.now(), 0))
        self.emit("costmap_cleared", x=odometry.pose.x, y=odometry.pose.y, radius_m=radius_m)
        return Status.SUCCESS


class _RecoveryMove(Leaf):
    """A move on the spot or straight back, commanded every tick until it is done; the robot is
    stopped whenever the leaf stops. A move that is not safe at the start is tried again each tick,
    the robot standing, for ``recovery.observe_wait_s`` (ground forgotten by ClearCostmapAroundRobot
    is unseen, which the footprint check refuses, until the next scans map it again). FAILURE when
    no part of the move is safe by then, or when it times out."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._started_s = 0.0
        self._start: Pose2D | None = None
        self._planned = False
        self._done = False

    def initialise(self) -> None:
        super().initialise()
        self._started_s = self.now()
        self._start = None
        self._planned = False
        self._done = False

    def plan(self, pose: Pose2D) -> bool:
        """Fix the move from the start pose; False when nothing of it is safe."""
        raise NotImplementedError

    def command(self, pose: Pose2D) -> Twist2D | None:
        """The command for this tick, or None when the move is done."""
        raise NotImplementedError

    def update(self) -> Status:
        odometry: Odometry | None = self.read("odometry", None)
        if odometry is None:
            return Status.RUNNING
        self.write("recovery", RecoveryState(self.now(), 0))
        if not self._planned:
            if not self.plan(odometry.pose):
                send_command(self, ZERO_TWIST)
                waited_s = self.now() - self._started_s
                return Status.FAILURE if waited_s >= self.config.recovery.observe_wait_s else Status.RUNNING
            self._planned = True
            self._start = odometry.pose
        twist = self.command(odometry.pose)
        if twist is None:
            send_command(self, ZERO_TWIST)
            return Status.SUCCESS
        if self.now() - self._started_s > self._time_allowance_s():
            send_command(self, ZERO_TWIST)
            return Status.FAILURE
        send_command(self, twist)
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        if self.context is not None and self.context.services is not None:
            send_command(self, ZERO_TWIST)

    def _time_allowance_s(self) -> float:
        """How long (s) the move may take: its ``time_allowance_s`` parameter, else
        ``recovery.motion_timeout_s``."""
        return float(self.params.get("time_allowance_s") or self.config.recovery.motion_timeout_s)


TIME_ALLOWANCE = ParamSpec(
    float, default=0.0, unit="s", doc="give up after this long; 0: recovery.motion_timeout_s"
)


@behaviour(
    "BackUp",
    params={
        "distance_m": ParamSpec(
            float, default=0.0, unit="m", doc="how far to reverse; 0: recovery.backup_distance_m"
        ),
        "speed_mps": ParamSpec(
            float, default=0.0, unit="m/s", doc="reversing speed; 0: recovery.backup_speed_mps"
        ),
        "time_allowance_s": TIME_ALLOWANCE,
    },
    reads={"odometry": ODOMETRY},
    writes={"command": COMMAND, "recovery": RECOVERY},
)
class BackUp(_RecoveryMove):
    """Reverse straight at the speed (``recovery.backup_speed_mps``) for the distance, or for the
    part of it that the footprint check allows (halved down to 5 cm); SUCCESS when done (Nav2's
    BackUp)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._distance_m = 0.0

    def plan(self, pose: Pose2D) -> bool:
        distance_m = self.params["distance_m"] or self.config.recovery.backup_distance_m
        grid = self.services.perception.costmap()
        while distance_m >= 0.05:
            if self.services.controller.motion_is_safe(pose, grid, -distance_m, 0.0):
                self._distance_m = distance_m
                return True
            distance_m /= 2.0
        return False

    def command(self, pose: Pose2D) -> Twist2D | None:
        start = self._start
        assert start is not None
        moved_m = -((pose.x - start.x) * math.cos(start.yaw) + (pose.y - start.y) * math.sin(start.yaw))
        if moved_m >= self._distance_m:
            return None
        return Twist2D(-(self.params["speed_mps"] or self.config.recovery.backup_speed_mps), 0.0)


@behaviour(
    "TurnToGoal",
    reads={"odometry": ODOMETRY, "goal": GOAL},
    writes={"command": COMMAND, "recovery": RECOVERY},
)
class TurnToGoal(_RecoveryMove):
    """Turn on the spot to face the goal, so that the tilted LiDAR sees the way there; SUCCESS
    when within ``recovery.face_goal_tolerance_rad`` (at once if already), FAILURE when the
    footprint cannot turn there safely."""

    def plan(self, pose: Pose2D) -> bool:
        goal: Point2D | None = self.read("goal", None)
        if goal is None:
            return False
        turn = self._error(pose)
        if abs(turn) <= self.config.recovery.face_goal_tolerance_rad:
            return True
        return self.services.controller.motion_is_safe(pose, self.services.perception.costmap(), 0.0, turn)

    def _error(self, pose: Pose2D) -> float:
        goal: Point2D = self.read("goal")
        bearing = math.atan2(goal[1] - pose.y, goal[0] - pose.x)
        return math.remainder(bearing - pose.yaw, math.tau)

    def command(self, pose: Pose2D) -> Twist2D | None:
        error = self._error(pose)
        recovery = self.config.recovery
        if abs(error) <= recovery.face_goal_tolerance_rad:
            return None
        # Slow down into the heading: no faster than 2 rad/s per radian left.
        return Twist2D(0.0, math.copysign(min(recovery.turn_rate_rad_s, 2.0 * abs(error)), error))


SPIN_TOLERANCE_RAD = 0.05
"""A Spin ends within this angle (rad) of the turn it was asked for."""


@behaviour(
    "Spin",
    params={
        "angle_rad": ParamSpec(
            float,
            default=math.pi / 2,
            unit="rad",
            doc="turn on the spot by this angle (positive: left)",
        ),
        "time_allowance_s": TIME_ALLOWANCE,
    },
    reads={"odometry": ODOMETRY},
    writes={"command": COMMAND, "recovery": RECOVERY},
)
class Spin(_RecoveryMove):
    """Turn on the spot by ``angle_rad`` at ``recovery.turn_rate_rad_s`` (Nav2's Spin), so that
    the tilted LiDAR looks round; SUCCESS once turned, FAILURE when the footprint cannot turn that
    far safely or the turn times out."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._turned_rad = 0.0
        self._last_yaw = 0.0

    def plan(self, pose: Pose2D) -> bool:
        angle = self.params["angle_rad"]
        self._turned_rad, self._last_yaw = 0.0, pose.yaw
        return self.services.controller.motion_is_safe(pose, self.services.perception.costmap(), 0.0, angle)

    def command(self, pose: Pose2D) -> Twist2D | None:
        self._turned_rad += math.remainder(pose.yaw - self._last_yaw, math.tau)
        self._last_yaw = pose.yaw
        angle = self.params["angle_rad"]
        left = angle - self._turned_rad
        if abs(left) <= SPIN_TOLERANCE_RAD or left * angle < 0.0:  # turned, or just past it
            return None
        # Slow down into the end of the turn: no faster than 2 rad/s per radian left.
        return Twist2D(0.0, math.copysign(min(self.config.recovery.turn_rate_rad_s, 2.0 * abs(left)), left))


@behaviour("ClearEntireCostmap", writes={"recovery": RECOVERY})
class ClearEntireCostmap(Leaf):
    """Forget the whole map (the costmap and the elevation map), to be observed afresh (Nav2's
    ClearEntireCostmap); SUCCESS. Every cell becomes unseen, so the next plans go over unknown
    ground until the scans map it again."""

    def update(self) -> Status:
        grid = self.services.perception.costmap()
        rows, cols = grid.shape
        width_m, height_m = cols * grid.resolution_m, rows * grid.resolution_m
        centre_x, centre_y = grid.origin_x_m + width_m / 2.0, grid.origin_y_m + height_m / 2.0
        radius_m = math.hypot(width_m, height_m) / 2.0 + grid.resolution_m
        self.services.perception.clear_around(centre_x, centre_y, radius_m)
        self.write("recovery", RecoveryState(self.now(), 0))
        self.emit("costmap_cleared", x=centre_x, y=centre_y, radius_m=radius_m)
        return Status.SUCCESS
