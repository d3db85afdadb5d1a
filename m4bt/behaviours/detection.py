"""The failure detectors as condition leaves: SUCCESS means "switch to aerial".

Each detector feeds the new timestamped signals on its ports to a monitor of
:mod:`m4bt.behaviours.detectors` (or, for Impassable, to the mode selector) and fails
while nothing is wrong. When it fires it writes its reason code to ``switch_reason`` and
*latches*: it keeps returning SUCCESS until a ResetDetectors leaf writes a newer
``reset_stamp``. After a reset it ignores every sample stamped at or before the reset.
"""

from __future__ import annotations

import functools
import math
from typing import Any, ClassVar

import numpy as np
from py_trees.common import Status

from m4bt.behaviours.aerial import RESET_STAMP, SWITCH_REASON
from m4bt.behaviours.base import Leaf, behaviour
from m4bt.behaviours.detectors import NoPathMonitor, PathProgress, RetryLoopMonitor, SpinMonitor, StuckMonitor
from m4bt.behaviours.navigation import ABORT, COMMAND, GOAL, ODOMETRY, PATH, PLAN
from m4bt.behaviours.recovery import RECOVERY
from m4bt.behaviours.signals import NavigationAbort, Odometry, Point2D, StampedPlan, VelocityCommand
from m4bt.planning.geometry import length_left_m
from m4bt.planning.shape import Footprint, label_radius_m
from m4bt.types import ZERO_TWIST, ReasonCode


class DetectorLeaf(Leaf):
    """Latching, reset handling and new-sample tracking shared by the detector leaves."""

    REASON: ClassVar[ReasonCode]

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.latched = False
        self._reset_s = -math.inf
        self._seen_s: dict[str, float] = {}

    def fresh(self, port: str) -> Any:
        """The value on ``port`` if it is newer than the last one seen and than the last reset, else None."""
        value = self.read(port, None)
        if value is None:
            return None
        stamp_s: float = value.stamp_s
        if stamp_s <= self._reset_s or stamp_s <= self._seen_s.get(port, -math.inf):
            return None
        self._seen_s[port] = stamp_s
        return value

    def observe(self) -> bool:
        """Feed the new samples; True when the failure is detected."""
        raise NotImplementedError

    def reset_monitor(self) -> None:
        """Forget the detector's signal history."""

    def update(self) -> Status:
        reset_s: float = self.read("reset_stamp", -math.inf)
        if reset_s > self._reset_s:
            self._reset_s = reset_s
            self.latched = False
            self.reset_monitor()
        if not self.latched and self.observe():
            self.latched = True
            self.write("switch_reason", self.REASON)
            self.emit("detector_fired", reason=self.REASON.value)
        if self.latched:
            self.reason = self.REASON
            return Status.SUCCESS
        return Status.FAILURE


_DETECTOR_PORTS = {"reset_stamp": RESET_STAMP}
_DETECTOR_WRITES = {"switch_reason": SWITCH_REASON}


@behaviour(
    "SpinDetector",
    reads={"odometry": ODOMETRY, "command": COMMAND, **_DETECTOR_PORTS},
    writes=_DETECTOR_WRITES,
    is_condition=True,
)
class SpinDetector(DetectorLeaf):
    """SPIN: yawing on the spot (|w_z| high, |v_x| low) against or without the command, for longer
    than the limit, seen twice; a rotation that the latest ``/cmd_vel`` asked for is no spin.

    See :class:`~m4bt.behaviours.detectors.SpinMonitor` for what "seen twice" means.
    """

    REASON = ReasonCode.SPIN

    @functools.cached_property
    def monitor(self) -> SpinMonitor:
        return SpinMonitor.from_config(self.config.detectors)

    def reset_monitor(self) -> None:
        self.monitor.reset()

    def observe(self) -> bool:
        odometry: Odometry | None = self.fresh("odometry")
        if odometry is None:
            return self.monitor.fired
        command: VelocityCommand | None = self.read("command", None)
        commanded_w = command.twist.w_rad_s if command is not None else 0.0
        twist = odometry.twist
        return self.monitor.observe(odometry.stamp_s, twist.v_mps, twist.w_rad_s, commanded_w)


@behaviour(
    "StuckDetector",
    reads={
        "odometry": ODOMETRY,
        "goal": GOAL,
        "path": PATH,
        "recovery": RECOVERY,
        "command": COMMAND,
        **_DETECTOR_PORTS,
    },
    writes=_DETECTOR_WRITES,
    is_condition=True,
)
class StuckDetector(DetectorLeaf):
    """STUCK: within the window, neither the path length left (on the path being followed) shrank,
    nor the robot moved along its path (:class:`~m4bt.behaviours.detectors.PathProgress`), nor
    the straight distance to the goal changed, by the limit; or, over the longer
    ``stuck_no_gain_window_s``, the robot came no closer to the goal than its best and reached no
    new ground (routes that keep changing). A ground recovery that runs (a newer ``/recovery``)
    starts both afresh: a recovery is no stall. A robot that was commanded to stand still (the
    latest ``/cmd_vel`` is zero) starts the short window afresh and pauses the long one: the
    controller holds it at rest until its first costmap, and a robot told to wait is not
    stalled."""

    REASON = ReasonCode.STUCK

    @functools.cached_property
    def monitor(self) -> StuckMonitor:
        return StuckMonitor.from_config(self.config.detectors)

    @functools.cached_property
    def along_path(self) -> PathProgress:
        return PathProgress()

    def reset_monitor(self) -> None:
        self.monitor.reset()
        self.along_path.reset()

    def observe(self) -> bool:
        command: VelocityCommand | None = self.read("command", None)
        if self.fresh("recovery") is not None:
            self.reset_monitor()
            return False
        if command is not None and command.twist == ZERO_TWIST:
            self.monitor.restart_window()
            self.along_path.reset()
            return False
        goal: Point2D | None = self.read("goal", None)
        odometry: Odometry | None = self.fresh("odometry")
        if odometry is None or goal is None:
            return self.monitor.fired
        pose = odometry.pose
        distance_m = pose.distance_to(goal[0], goal[1])
        path = self.read("path", None)
        path_xy = np.asarray(path, dtype=np.float64) if path is not None and len(path) > 0 else None
        path_left_m = math.nan
        moved_m = self.along_path.advance((pose.x, pose.y), path_xy)
        if path_xy is not None:
            path_left_m = length_left_m(path_xy, np.array([pose.x, pose.y]))
        else:
            moved_m = math.nan
        return self.monitor.observe(
            odometry.stamp_s, goal, distance_m, path_left_m, moved_m, (pose.x, pose.y)
        )


@behaviour(
    "RetryLoopDetector",
    reads={"abort": ABORT, **_DETECTOR_PORTS},
    writes=_DETECTOR_WRITES,
    is_condition=True,
)
class RetryLoopDetector(DetectorLeaf):
    """RETRY_LOOP: enough ground-navigation aborts (failed plans or controller aborts) within the window."""

    REASON = ReasonCode.RETRY_LOOP

    @functools.cached_property
    def monitor(self) -> RetryLoopMonitor:
        return RetryLoopMonitor.from_config(self.config.detectors)

    def reset_monitor(self) -> None:
        self.monitor.reset()

    def observe(self) -> bool:
        abort: NavigationAbort | None = self.fresh("abort")
        if abort is None:
            return self.monitor.fired
        return self.monitor.observe_abort(abort.stamp_s)


@behaviour(
    "NoPathTwiceDetector",
    reads={"plan": PLAN, **_DETECTOR_PORTS},
    writes=_DETECTOR_WRITES,
    is_condition=True,
)
class NoPathTwiceDetector(DetectorLeaf):
    """NO_PATH: the planner found no path ``detectors.no_path_count`` times in a row."""

    REASON = ReasonCode.NO_PATH

    @functools.cached_property
    def monitor(self) -> NoPathMonitor:
        return NoPathMonitor.from_config(self.config.detectors)

    def reset_monitor(self) -> None:
        self.monitor.reset()

    def observe(self) -> bool:
        plan: StampedPlan | None = self.fresh("plan")
        if plan is None:
            return self.monitor.fired
        return self.monitor.observe(plan.stamp_s, plan.result.found)


@behaviour(
    "ImpassableDetector",
    reads={"plan": PLAN, "goal": GOAL, **_DETECTOR_PORTS},
    writes=_DETECTOR_WRITES,
    is_condition=True,
)
class ImpassableDetector(DetectorLeaf):
    """IMPASSABLE: the newest path to the current goal is impassable for the mode selector (a known
    cost above 80, on the costmap it was planned on) *ahead of the robot*: the cells whose labels'
    disc reaches the robot's own footprint at the path's start (footprint corner plus label
    radius, 0.66 m) are not judged, since the robot stands there and the LiDAR sees that ground
    least. A plan without its costmap is judged by its own highest cost."""

    REASON = ReasonCode.IMPASSABLE

    @functools.cached_property
    def skip_m(self) -> float:
        return Footprint.from_config(self.config).circumscribed_radius_m + label_radius_m(self.config)

    def observe(self) -> bool:
        goal: Point2D | None = self.read("goal", None)
        plan: StampedPlan | None = self.fresh("plan")
        if plan is None or not plan.result.found or plan.goal_xy != goal:
            return False
        return self.services.mode_selector.impassable(plan.result, plan.grid, self.skip_m)


@behaviour(
    "ControllerAbortedDetector",
    reads={"abort": ABORT, **_DETECTOR_PORTS},
    writes=_DETECTOR_WRITES,
    is_condition=True,
)
class ControllerAbortedDetector(DetectorLeaf):
    """CONTROLLER_ABORTED: the local controller aborted following; fires at once."""

    REASON = ReasonCode.CONTROLLER_ABORTED

    def observe(self) -> bool:
        abort: NavigationAbort | None = self.fresh("abort")
        return abort is not None and abort.reason == ReasonCode.CONTROLLER_ABORTED
