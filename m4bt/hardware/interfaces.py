"""The ``Robot`` protocol: what the tree's leaves need from a robot, simulated or real.

Two backends implement it: ``m4bt.sim.robot`` (the default) and ``m4bt.ros`` (a robot
over ROS 2). Leaves never know which one they talk to.
"""

from __future__ import annotations

from concurrent.futures import Future
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from m4bt.types import Mode, Pose2D, ReasonCode, Twist2D


@dataclass(frozen=True)
class PointCloudFrame:
    """One LiDAR scan in the *level* frame of the robot's pose, what the elevation map fuses.

    The level frame sits at the pose's x, y with its yaw, its z up along gravity from the map's
    zero: FAST-LIO's ``/cloud_registered_body`` turned by the body's roll and pitch and lifted by
    its height (:meth:`m4bt.ros.mount.LidarMount.level_scan` on the robot, the simulator's own
    levelling in-process), so that the heights stay right when the body tilts on rough ground.

    ``points`` is ``(N, 3) float32`` in metres; ``sensor_origin`` is the LiDAR's position in
    the level frame (metres); ``pose`` is the body pose in the map frame at ``stamp_s``;
    ``ground_z_m`` is the height (m, level frame) of the ground under the robot, where the body
    origin lies.
    """

    points: npt.NDArray[np.float32]
    sensor_origin: tuple[float, float, float]
    pose: Pose2D
    stamp_s: float
    ground_z_m: float = 0.0


class RequestRefusedError(RuntimeError):
    """A robot refused a transform or flight request: ``reason`` is TRANSFORM_REFUSED or
    FLIGHT_REFUSED, and the message says why (``flight_outside_aerial_mode: ...``). The leaves
    report the reason code; the message reaches the event log and, over ROS, the feedback."""

    def __init__(self, reason: ReasonCode, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class RequestCanceledError(RuntimeError):
    """A flight ended short because it was cancelled (``reason`` CANCELED): the robot landed
    where it was. The message says where."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.reason = ReasonCode.CANCELED


class Robot(Protocol):
    """A ground-aerial robot as the mission tree sees it."""

    def pose(self) -> Pose2D:
        """Latest pose estimate in the map frame."""
        ...

    def velocity(self) -> Twist2D:
        """Latest estimated body velocity (what the spin and stuck detectors read)."""
        ...

    def point_cloud(self) -> PointCloudFrame | None:
        """The newest scan not yet returned, or None when there is none."""
        ...

    def send_velocity(self, twist: Twist2D) -> None:
        """Command a ground velocity; the drive stops by itself if commands stop coming."""
        ...

    def mode(self) -> Mode:
        """Current locomotion mode."""
        ...

    def transform(self, to_mode: Mode) -> Future[bool]:
        """Start folding the appendages into ``to_mode``; the future resolves when done.

        A request the robot refuses at once (busy) fails with :class:`RequestRefusedError`."""
        ...

    def fly_to(self, x: float, y: float) -> Future[bool]:
        """Fly in aerial mode to (x, y) in the map frame and land there.

        A request the robot refuses at once (not in aerial mode, busy, a landing spot outside the
        world or not free) fails with :class:`RequestRefusedError`. Cancelling the future (a
        halted leaf) lands the robot where it is, at once: the simulator's and the ROS robot's do;
        a robot that cannot finishes the flight. A transform that has started always finishes."""
        ...
