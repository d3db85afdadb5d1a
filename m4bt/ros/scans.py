"""FAST-LIO's scan and pose streams into :class:`~m4bt.hardware.interfaces.PointCloudFrame` objects.

FAST-LIO publishes ``/cloud_registered_body`` and ``/Odometry`` for each scan with the same
stamp, in either order. :class:`LioScans` turns each pose into the ``base_link`` pose in
``map`` (through the LiDAR mount) and pairs a scan with the pose nearest its stamp (within
``ros.cloud_pose_tolerance_s``); the frame's points are in the level frame of that pose
(:meth:`~m4bt.ros.mount.LidarMount.level_scan`: heights from the map's zero, whatever the
body's roll, pitch or height). A scan that comes before its pose waits for it; one whose
pose never comes is dropped and counted.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from nav_msgs.msg import Odometry
from sensor_msgs.msg import PointCloud2

from m4bt.config import RosConfig
from m4bt.hardware.interfaces import PointCloudFrame
from m4bt.ros.conversions import pointcloud2_to_xyz, pose_to_pose2d, stamp_to_seconds
from m4bt.ros.drops import DropCounter, DropReason
from m4bt.ros.mount import FloatArray, LidarMount, SensorPose, planar_pose
from m4bt.types import Pose2D

_POSES_KEPT = 64
"""LIO poses kept for pairing (6 s at 10 Hz)."""


class LioScans:
    """Pairs FAST-LIO scans with their poses; see the module docstring. Not thread-safe."""

    def __init__(self, mount: LidarMount, config: RosConfig, drops: DropCounter) -> None:
        self._mount = mount
        self._config = config
        self.drops = drops
        self.pose: Pose2D | None = None
        """The newest ``base_link`` pose in ``map`` (None before the first)."""
        self.pose_stamp_s = -math.inf
        self._poses: deque[tuple[float, Pose2D]] = deque(maxlen=_POSES_KEPT)
        self._transforms: dict[float, FloatArray] = {}
        self._waiting: tuple[float, npt.NDArray[np.float32]] | None = None
        self._frame: PointCloudFrame | None = None
        self.scans_paired = 0

    def add_lio(self, msg: Odometry) -> Pose2D | None:
        """Take one ``/Odometry``; returns the ``base_link`` pose, or None when the message was dropped."""
        if pose_to_pose2d(msg.pose.pose, self.drops, self._config.quaternion_norm_tolerance) is None:
            return None
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        transform = self._mount.base_transform(SensorPose((p.x, p.y, p.z), (q.x, q.y, q.z, q.w)))
        pose = planar_pose(transform)
        stamp_s = stamp_to_seconds(msg.header.stamp)
        if self._poses and stamp_s <= self._poses[-1][0]:
            self.drops.drop(DropReason.STAMP_NOT_INCREASING, f"LIO pose at {stamp_s:.3f} s")
            return None
        self.pose, self.pose_stamp_s = pose, stamp_s
        if len(self._poses) == self._poses.maxlen:
            self._transforms.pop(self._poses[0][0], None)
        self._poses.append((stamp_s, pose))
        self._transforms[stamp_s] = transform
        if self._waiting is not None:
            self._pair(*self._waiting)
        return pose

    def add_cloud(self, msg: PointCloud2) -> None:
        """Take one ``/cloud_registered_body``; it becomes a frame once its pose is known."""
        points = pointcloud2_to_xyz(msg, self.drops)
        if points is None:
            return
        if self._waiting is not None:
            self.drops.drop(DropReason.NO_POSE_FOR_CLOUD, "a newer scan came before the LIO pose of the last")
        self._pair(stamp_to_seconds(msg.header.stamp), points)

    def take(self) -> PointCloudFrame | None:
        """The newest paired scan not yet taken (an older one not taken is replaced), or None."""
        frame, self._frame = self._frame, None
        return frame

    def _pair(self, stamp_s: float, points: npt.NDArray[np.float32]) -> None:
        nearest = nearest_index(self._poses, stamp_s, self._config.cloud_pose_tolerance_s)
        self._waiting = None
        if nearest is not None:
            pose_stamp_s, pose = self._poses[nearest]
            level, origin = self._mount.level_scan(points, self._transforms[pose_stamp_s])
            ground_z_m = float(self._transforms[pose_stamp_s][2, 3])  # base_link lies on the ground
            self._frame = PointCloudFrame(level, origin, pose, stamp_s, ground_z_m)
            self.scans_paired += 1
        elif self.pose_stamp_s > stamp_s:
            self.drops.drop(DropReason.NO_POSE_FOR_CLOUD, f"no LIO pose near the scan at {stamp_s:.3f} s")
        else:
            self._waiting = (stamp_s, points)


def nearest_index(poses: Sequence[tuple[float, Pose2D]], stamp_s: float, tolerance_s: float) -> int | None:
    """Index of the pose (``poses`` in stamp order) nearest to ``stamp_s``, if within ``tolerance_s``."""
    stamps = [stamp for stamp, _ in poses]
    index = bisect.bisect_left(stamps, stamp_s)
    candidates = [i for i in (index - 1, index) if 0 <= i < len(poses)]
    if not candidates:
        return None
    best = min(candidates, key=lambda i: abs(stamps[i] - stamp_s))
    return best if abs(stamps[best] - stamp_s) <= tolerance_s else None
