"""A Livox MID-360-like LiDAR that ray-casts against a :class:`~m4bt.sim.terrain.Terrain`.

The sensor
----------
In its own frame (x forward, z up when upright) the MID-360 fires beams all around in
azimuth, at elevations between ``lidar_elevation_min_rad`` and ``lidar_elevation_max_rad``
(-7 to 52 deg). Beam directions follow a low-discrepancy (R2) sequence that continues from
scan to scan, so that, like the real sensor's rosette, no two scans repeat and the field
fills in over time; elevations are spread uniformly in solid angle. Each scan has
``lidar_points_per_scan`` beams (20,000 per 0.1 s, the 200,000 points/s of the datasheet).
A beam returns the first ground it meets, with Gaussian range noise of
``lidar_range_noise_m``; beams that meet nothing within ``lidar_max_range_m`` or inside
the terrain's grid, or that come back closer than ``lidar_min_range_m``, are lost (counted).

The mount (as on M4)
--------------------
The sensor is upside down with its axis tilted ``lidar_tilt_from_inverted_vertical_rad``
(30 deg) from straight down toward the body-frame azimuth ``lidar_tilt_direction_rad``
(forward by default), at ``lidar_mount_xyz_m`` in the body frame (x forward, y left, z up,
origin on the ground under the robot). Inverted, the -7..52 deg band becomes a thick cone
38..97 deg from the sensor's axis, so the ground all around the robot is in view except a
blind patch below and ahead of the sensor.

Points come out as ``(N, 3) float32`` in the body frame, as FAST-LIO's
``/cloud_registered_body``, wrapped with the sensor origin, pose and stamp in a
:class:`m4bt.hardware.interfaces.PointCloudFrame`; :func:`level_frame` turns them into the level
frame that perception fuses, as the robot's side does with FAST-LIO's pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numba
import numpy as np
import numpy.typing as npt

from m4bt.config import RobotConfig, SimConfig
from m4bt.hardware.interfaces import PointCloudFrame
from m4bt.sim.terrain import Terrain
from m4bt.types import Pose2D

_PLASTIC_NUMBER = 1.324717957244746
"""The root of x^3 = x + 1; its powers give the R2 low-discrepancy sequence (Roberts 2018)."""


@dataclass(frozen=True)
class BodyAttitude:
    """The body's tilt and height: roll and pitch (rad, REP-103 fixed axes) and the height of the
    body origin, on the ground under the robot (m, from the map's zero)."""

    roll_rad: float
    pitch_rad: float
    z_m: float


def level_frame(frame: PointCloudFrame, attitude: BodyAttitude) -> PointCloudFrame:
    """A body-frame scan in the level frame of its pose: turned by the roll and pitch, lifted by the
    height, so that z is along gravity from the map's zero (``PointCloudFrame``)."""
    rotation = rotation_matrix(attitude.roll_rad, attitude.pitch_rad, 0.0)
    lift = np.array([0.0, 0.0, attitude.z_m])
    points = frame.points.astype(np.float64) @ rotation.T + lift
    origin = rotation @ np.asarray(frame.sensor_origin, dtype=np.float64) + lift
    return replace(
        frame,
        points=points.astype(np.float32),
        sensor_origin=(float(origin[0]), float(origin[1]), float(origin[2])),
        ground_z_m=attitude.z_m,
    )


def rotation_matrix(roll_rad: float, pitch_rad: float, yaw_rad: float) -> npt.NDArray[np.float64]:
    """Body-to-world rotation Rz(yaw) Ry(pitch) Rx(roll) (REP-103 fixed-axis roll, pitch, yaw)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def mount_rotation(robot: RobotConfig) -> npt.NDArray[np.float64]:
    """Sensor-to-body rotation: upside down, axis tilted from straight down toward the tilt direction."""
    inverted = rotation_matrix(math.pi, 0.0, 0.0)
    tilt = robot.lidar_tilt_from_inverted_vertical_rad
    direction = robot.lidar_tilt_direction_rad
    # Tilting the downward axis toward azimuth `direction` is a rotation by -tilt about the
    # horizontal axis at azimuth direction + 90 deg (Rodrigues' formula).
    axis = np.array([-math.sin(direction), math.cos(direction), 0.0])
    cross = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    lean = np.eye(3) + math.sin(-tilt) * cross + (1.0 - math.cos(-tilt)) * cross @ cross
    rotation: npt.NDArray[np.float64] = lean @ inverted
    return rotation


class Mid360:
    """The simulated MID-360; each :meth:`scan` continues the beam pattern of the previous one.

    ``seed`` fixes the range noise, so that a run is reproducible.
    """

    def __init__(self, config: SimConfig, robot: RobotConfig, seed: int = 0) -> None:
        self.config = config
        self.mount_rotation = mount_rotation(robot)
        self.sensor_origin = tuple(float(v) for v in robot.lidar_mount_xyz_m)
        self._rng = np.random.default_rng(seed)
        self._next_beam = 0
        self.last_lost = 0
        """Beams of the latest scan that brought no point back."""

    def beam_directions(self, count: int) -> npt.NDArray[np.float64]:
        """The next ``count`` beam directions, unit vectors (count, 3) in the sensor frame."""
        index = self._next_beam + np.arange(count, dtype=np.float64)
        self._next_beam += count
        u = np.mod(0.5 + index / _PLASTIC_NUMBER, 1.0)
        v = np.mod(0.5 + index / _PLASTIC_NUMBER**2, 1.0)
        azimuth = 2.0 * math.pi * u
        low, high = (
            math.sin(self.config.lidar_elevation_min_rad),
            math.sin(self.config.lidar_elevation_max_rad),
        )
        sin_elevation = low + v * (high - low)
        cos_elevation = np.sqrt(1.0 - sin_elevation**2)
        return np.stack(
            [cos_elevation * np.cos(azimuth), cos_elevation * np.sin(azimuth), sin_elevation], axis=1
        )

    def scan(
        self,
        terrain: Terrain,
        pose: Pose2D,
        stamp_s: float,
        base_z_m: float = 0.0,
        roll_rad: float = 0.0,
        pitch_rad: float = 0.0,
    ) -> PointCloudFrame:
        """One scan from the robot at ``pose`` (its body origin at height ``base_z_m``, tilted by
        roll and pitch): the returned points are in the body frame."""
        config = self.config
        sensor_dirs = self.beam_directions(config.lidar_points_per_scan)
        body_dirs = sensor_dirs @ self.mount_rotation.T
        body_to_world = rotation_matrix(roll_rad, pitch_rad, pose.yaw)
        world_dirs = body_dirs @ body_to_world.T
        origin_body = np.array(self.sensor_origin)
        origin_world = body_to_world @ origin_body + np.array([pose.x, pose.y, base_z_m])
        ranges = cast_rays(terrain, origin_world, world_dirs, config.lidar_max_range_m)
        noisy = ranges + self._rng.normal(0.0, config.lidar_range_noise_m, ranges.shape)
        returned = np.isfinite(ranges) & (noisy >= config.lidar_min_range_m)
        self.last_lost = int(ranges.size - np.count_nonzero(returned))
        points = origin_body + noisy[returned, None] * body_dirs[returned]
        return PointCloudFrame(
            points=points.astype(np.float32),
            sensor_origin=(self.sensor_origin[0], self.sensor_origin[1], self.sensor_origin[2]),
            pose=pose,
            stamp_s=stamp_s,
        )


def cast_rays(
    terrain: Terrain,
    origin: npt.ArrayLike,
    directions: npt.NDArray[np.float64],
    max_range_m: float,
) -> npt.NDArray[np.float64]:
    """Distance (m) along each unit direction (N, 3) from ``origin`` (3,) to the first ground,
    exact for the piecewise-constant height field; NaN where none lies within ``max_range_m``
    inside the grid."""
    origin_xyz = np.asarray(origin, dtype=np.float64).reshape(3)
    dirs = np.ascontiguousarray(directions, dtype=np.float64).reshape(-1, 3)
    out = np.empty(dirs.shape[0], dtype=np.float64)
    _cast_kernel(
        np.ascontiguousarray(terrain.height_m, dtype=np.float64),
        terrain.origin_x_m,
        terrain.origin_y_m,
        terrain.resolution_m,
        float(terrain.height_m.max()),
        origin_xyz,
        dirs,
        max_range_m,
        out,
    )
    return out


@numba.njit(parallel=True, cache=True)
def _cast_kernel(
    height: npt.NDArray[np.float64],
    grid_x: float,
    grid_y: float,
    resolution: float,
    highest: float,
    origin: npt.NDArray[np.float64],
    dirs: npt.NDArray[np.float64],
    max_range: float,
    out: npt.NDArray[np.float64],
) -> None:  # pragma: no cover - compiled
    """Walk each ray through the grid cell by cell (Amanatides-Woo) until it dips below a cell's top."""
    rows, cols = height.shape
    gx0 = (origin[0] - grid_x) / resolution
    gy0 = (origin[1] - grid_y) / resolution
    oz = origin[2]
    for k in numba.prange(dirs.shape[0]):
        dx, dy, dz = dirs[k, 0], dirs[k, 1], dirs[k, 2]
        out[k] = np.nan
        # Grid units per metre along the ray.
        sx, sy = dx / resolution, dy / resolution
        # Clip the ray to the grid's square (slab method), in metres along the ray.
        t_enter, t_exit = 0.0, max_range
        if sx != 0.0:
            ta, tb = (0.0 - gx0) / sx, (cols - gx0) / sx
            t_enter, t_exit = max(t_enter, min(ta, tb)), min(t_exit, max(ta, tb))
        elif not 0.0 <= gx0 < cols:
            continue
        if sy != 0.0:
            ta, tb = (0.0 - gy0) / sy, (rows - gy0) / sy
            t_enter, t_exit = max(t_enter, min(ta, tb)), min(t_exit, max(ta, tb))
        elif not 0.0 <= gy0 < rows:
            continue
        if t_enter >= t_exit:
            continue
        gx, gy = gx0 + t_enter * sx, gy0 + t_enter * sy
        col = min(max(int(gx), 0), cols - 1)  # gx >= 0 up to rounding
        row = min(max(int(gy), 0), rows - 1)
        step_col = 1 if sx > 0.0 else -1
        step_row = 1 if sy > 0.0 else -1
        if sx != 0.0:
            next_x = (col + (1 if sx > 0.0 else 0) - gx0) / sx
            delta_x = abs(1.0 / sx)
        else:
            next_x, delta_x = np.inf, np.inf
        if sy != 0.0:
            next_y = (row + (1 if sy > 0.0 else 0) - gy0) / sy
            delta_y = abs(1.0 / sy)
        else:
            next_y, delta_y = np.inf, np.inf
        t_in = t_enter
        while t_in < t_exit:
            t_out = min(next_x, next_y, t_exit)
            top = height[row, col]
            z_in = oz + t_in * dz
            if z_in <= top:
                out[k] = t_in
                break
            if oz + t_out * dz <= top:
                out[k] = (top - oz) / dz
                break
            if dz >= 0.0 and z_in > highest:
                break
            if next_x < next_y:
                col += step_col
                next_x += delta_x
            else:
                row += step_row
                next_y += delta_y
            t_in = t_out
            if col < 0 or col >= cols or row < 0 or row >= rows:
                break
