"""The LiDAR mount: from FAST-LIO's frames to the robot's ``base_link`` and ``map``.

FAST-LIO publishes the scan in the sensor's body frame (``/cloud_registered_body``) and the
sensor's pose in ``camera_init``, the sensor frame at start-up (``/Odometry``). On M4 the
MID-360 is mounted upside down and tilted, so both are turned into the robot's frames
with the mount, the rigid transform ``M`` from the sensor frame to ``base_link``
(rotation ``R``, translation ``t``: the sensor origin in ``base_link``):

* a point: ``p_base = R p_sensor + t``;
* the pose: ``map`` is ``camera_init`` corrected by the mount (the thesis's
  ``camera_init_corrected``): ``base_link`` at start-up, level, is the map origin. So
  ``T_map_base = M T_camera_init_sensor M^-1``; the robot's planar pose is its x, y and yaw;
* a scan for the elevation map: the points in the *level* frame of the pose, at the base's
  x, y and yaw but with z along gravity from the map's zero (:meth:`LidarMount.level_scan`),
  so that heights stay right when the body rolls, pitches or leaves the ground.

The inverse direction serves the simulator node, which publishes like FAST-LIO. The mount's
figures are the robot section's (``robot.lidar_mount_xyz_m``, ``robot.lidar_tilt_from_inverted_vertical_rad``,
``robot.lidar_tilt_direction_rad``), which the simulator reads too: one robot, one mount.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from m4bt.config import M4Config
from m4bt.types import Pose2D

FloatArray = npt.NDArray[np.float64]


def quaternion_to_matrix(x: float, y: float, z: float, w: float) -> FloatArray:
    """The 3 x 3 rotation of a quaternion (normalised here)."""
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quaternion(rotation: FloatArray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a 3 x 3 rotation, w >= 0 (Shepperd's method: stable for every rotation)."""
    r = rotation
    trace = float(r[0, 0] + r[1, 1] + r[2, 2])
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = ((r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s)
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = (0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s)
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = ((r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = ((r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s, (r[1, 0] - r[0, 1]) / s)
    x, y, z, w = (float(v) for v in q)
    return (-x, -y, -z, -w) if w < 0 else (x, y, z, w)


def _homogeneous(rotation: FloatArray, translation: npt.ArrayLike) -> FloatArray:
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = np.asarray(translation, dtype=np.float64)
    return transform


def _planar(yaw: float, x: float, y: float) -> FloatArray:
    c, s = math.cos(yaw), math.sin(yaw)
    return _homogeneous(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), (x, y, 0.0))


def planar_pose(transform: FloatArray) -> Pose2D:
    """x, y and yaw (z-y-x Euler) of a 4 x 4 pose."""
    return Pose2D(
        float(transform[0, 3]), float(transform[1, 3]), math.atan2(transform[1, 0], transform[0, 0])
    )


@dataclass(frozen=True)
class SensorPose:
    """A 3-D pose of the sensor in ``camera_init``: position (m) and unit quaternion (x, y, z, w)."""

    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]


class LidarMount:
    """The sensor-to-``base_link`` transform: ``rotation`` (3 x 3) and ``translation`` (m)."""

    def __init__(self, rotation: npt.ArrayLike, translation: npt.ArrayLike) -> None:
        r = np.asarray(rotation, dtype=np.float64)
        t = np.asarray(translation, dtype=np.float64)
        if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-9) or np.linalg.det(r) < 0:
            raise ValueError(f"the mount rotation must be a 3 x 3 rotation matrix, got {r.tolist()}")
        if t.shape != (3,) or not np.isfinite(t).all():
            raise ValueError(f"the mount translation must be three finite numbers, got {t.tolist()}")
        self.rotation = r
        self.translation = t
        self._transform = _homogeneous(r, t)
        self._inverse = np.linalg.inv(self._transform)

    @property
    def sensor_origin(self) -> tuple[float, float, float]:
        """The sensor's position in ``base_link`` (m), as :class:`PointCloudFrame` wants it."""
        return (float(self.translation[0]), float(self.translation[1]), float(self.translation[2]))

    def points_to_base(self, points: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """(N, 3) float32 points from the sensor frame to ``base_link``."""
        base: npt.NDArray[np.float32] = (
            points @ self.rotation.T.astype(np.float32)
        ) + self.translation.astype(np.float32)
        return base

    def points_to_sensor(self, points: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """(N, 3) float32 points from ``base_link`` to the sensor frame."""
        sensor: npt.NDArray[np.float32] = (
            points - self.translation.astype(np.float32)
        ) @ self.rotation.astype(np.float32)
        return sensor

    def base_transform(self, sensor: SensorPose) -> FloatArray:
        """The 4 x 4 pose of ``base_link`` in ``map`` for a FAST-LIO sensor pose in ``camera_init``."""
        lio = _homogeneous(quaternion_to_matrix(*sensor.orientation), sensor.position)
        base: FloatArray = self._transform @ lio @ self._inverse
        return base

    def base_pose(self, sensor: SensorPose) -> Pose2D:
        """x, y, yaw of ``base_link`` in ``map`` for a FAST-LIO sensor pose in ``camera_init``."""
        return planar_pose(self.base_transform(sensor))

    def level_scan(
        self, points: npt.NDArray[np.float32], base: FloatArray
    ) -> tuple[npt.NDArray[np.float32], tuple[float, float, float]]:
        """Sensor-frame ``points`` and the sensor origin in the level frame of the 4 x 4 ``base`` pose.

        The level frame sits at the base's x, y with its yaw, z up along gravity from the map's
        zero: what the elevation map wants with the planar pose.
        """
        pose = planar_pose(base)
        to_level = np.linalg.inv(_planar(pose.yaw, pose.x, pose.y)) @ base @ self._transform
        rotation, offset = to_level[:3, :3].astype(np.float32), to_level[:3, 3]
        level: npt.NDArray[np.float32] = points @ rotation.T + offset.astype(np.float32)
        return level, (float(offset[0]), float(offset[1]), float(offset[2]))

    def sensor_pose(
        self, base: Pose2D, height_m: float = 0.0, roll_rad: float = 0.0, pitch_rad: float = 0.0
    ) -> SensorPose:
        """The FAST-LIO sensor pose in ``camera_init`` of a ``base_link`` pose ``height_m`` up, tilted
        by ``roll_rad`` and ``pitch_rad`` (REP-103 fixed axes: Rz(yaw) Ry(pitch) Rx(roll))."""
        from m4bt.sim.lidar import rotation_matrix  # the simulator node's direction only

        base_pose = _homogeneous(rotation_matrix(roll_rad, pitch_rad, base.yaw), (base.x, base.y, height_m))
        lio = self._inverse @ base_pose @ self._transform
        position = (float(lio[0, 3]), float(lio[1, 3]), float(lio[2, 3]))
        return SensorPose(position, matrix_to_quaternion(lio[:3, :3]))


def lidar_mount(config: M4Config) -> LidarMount:
    """The MID-360's mount of the configuration: ``robot.lidar_mount_xyz_m`` and the tilt of
    :func:`m4bt.sim.lidar.mount_rotation` (the simulator and the robot share one mount)."""
    from m4bt.sim.lidar import mount_rotation

    return LidarMount(mount_rotation(config.robot), config.robot.lidar_mount_xyz_m)
