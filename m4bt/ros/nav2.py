"""Nav2's controller server as m4bt's path follower, through its ``FollowPath`` action.

**Untested here**: the ROS 2 wheels that m4bt's tests run on have no ``nav2_msgs``, so this
module is only imported when ``ros.executive_controller`` is ``nav2``, and then refuses to
start unless ``nav2_msgs`` is installed (a system Jazzy install with Nav2).

:class:`Nav2FollowPath` is a ControllerService. Each new path that the FollowPath leaf
hands to :meth:`~Nav2FollowPath.compute` is sent as a ``FollowPath`` goal (replacing the
one before); the controller server then publishes ``/cmd_vel`` itself, so the robot does not
publish the leaf's commands while a goal is active (:meth:`~Nav2FollowPath.driving`). The
action's end becomes the leaf's status: succeeded -> SUCCEEDED; aborted, cancelled by the
server or rejected -> ABORTED with CONTROLLER_ABORTED, which feeds the controller-aborted
detector as the built-in controller's aborts do. When the leaf stops calling ``compute``
(it was halted) for two control periods, the goal is cancelled, and the server stops the
robot.
"""

from __future__ import annotations

import importlib.util
import logging
from typing import Any

import numpy as np
import numpy.typing as npt

from m4bt.config import ConfigError, M4Config
from m4bt.planning.controller import LocalController
from m4bt.ros.clock import RosClock
from m4bt.ros.conversions import path_message
from m4bt.ros.runtime import RosRuntime
from m4bt.types import ZERO_TWIST, ControlOutput, ControlStatus, CostGrid, Pose2D, ReasonCode, Twist2D

log = logging.getLogger(__name__)

HAS_NAV2 = importlib.util.find_spec("nav2_msgs") is not None
FOLLOW_PATH_ACTION = "follow_path"
"""Nav2's controller server serves FollowPath under this name (remappable)."""
_STATUS_SUCCEEDED = 4
"""action_msgs/GoalStatus.STATUS_SUCCEEDED."""
_WATCHDOG_PERIODS = 2.0
"""Control periods without a compute() call after which the goal is cancelled."""


class Nav2FollowPath:
    """Follows paths with Nav2's controller server (see the module docstring)."""

    def __init__(self, runtime: RosRuntime, config: M4Config, clock: RosClock) -> None:
        if not HAS_NAV2:
            raise ConfigError(
                "'ros.executive_controller' is 'nav2' but nav2_msgs is not installed: "
                "source a ROS 2 Jazzy install with Nav2, or use 'builtin'"
            )
        from nav2_msgs.action import FollowPath
        from rclpy.action import ActionClient

        self._action = FollowPath
        self._client = ActionClient(runtime.node, FollowPath, FOLLOW_PATH_ACTION)
        self._frame = config.ros.map_frame
        self._clock = clock
        self._period_s = 1.0 / config.controller.rate_hz
        self._path: npt.NDArray[np.float64] | None = None
        self._goal_handle: Any = None
        self._outcome: ControlOutput | None = None
        self._last_compute_s = -float("inf")
        self._footprint_checker = LocalController.from_config(config)
        runtime.node.create_timer(self._period_s, self._watchdog)

    def motion_is_safe(self, pose: Pose2D, grid: CostGrid, forward_m: float, turn_rad: float) -> bool:
        """The recovery moves are m4bt's own: checked with the built-in controller's footprint."""
        return self._footprint_checker.motion_is_safe(pose, grid, forward_m, turn_rad)

    def driving(self) -> bool:
        """True while a FollowPath goal is active: Nav2, not m4bt, commands the wheels."""
        return self._goal_handle is not None and self._outcome is None

    def reset(self) -> None:
        self._cancel()
        self._path = None
        self._outcome = None

    def compute(
        self,
        pose: Pose2D,
        velocity: Twist2D,
        path_xy: npt.NDArray[np.float64],
        grid: CostGrid,
        now_s: float,
    ) -> ControlOutput:
        self._last_compute_s = now_s
        if self._outcome is not None:
            return self._outcome
        if self._path is None or not np.array_equal(self._path, path_xy):
            self._send(np.array(path_xy, dtype=np.float64, copy=True), now_s)
        return ControlOutput(ZERO_TWIST, ControlStatus.RUNNING)

    def _send(self, path_xy: npt.NDArray[np.float64], now_s: float) -> None:
        if not self._client.server_is_ready():
            self._outcome = ControlOutput(ZERO_TWIST, ControlStatus.ABORTED, ReasonCode.CONTROLLER_ABORTED)
            log.error("Nav2's %s action server is not available", FOLLOW_PATH_ACTION)
            return
        self._path = path_xy
        goal = self._action.Goal()
        goal.path = path_message(path_xy, self._frame, now_s)
        self._client.send_goal_async(goal).add_done_callback(self._on_goal_response)

    def _on_goal_response(self, future: Any) -> None:
        handle = future.result()
        if not handle.accepted:
            self._outcome = ControlOutput(ZERO_TWIST, ControlStatus.ABORTED, ReasonCode.CONTROLLER_ABORTED)
            return
        self._goal_handle = handle
        handle.get_result_async().add_done_callback(lambda result: self._on_result(handle, result))

    def _on_result(self, handle: Any, future: Any) -> None:
        if handle is not self._goal_handle:
            return  # a goal replaced by a newer path
        self._goal_handle = None
        if future.result().status == _STATUS_SUCCEEDED:
            self._outcome = ControlOutput(ZERO_TWIST, ControlStatus.SUCCEEDED)
        else:
            self._outcome = ControlOutput(ZERO_TWIST, ControlStatus.ABORTED, ReasonCode.CONTROLLER_ABORTED)

    def _watchdog(self) -> None:
        if self.driving() and self._clock.now() - self._last_compute_s > _WATCHDOG_PERIODS * self._period_s:
            self._cancel()

    def _cancel(self) -> None:
        if self._goal_handle is not None:
            self._goal_handle.cancel_goal_async()
            self._goal_handle = None
