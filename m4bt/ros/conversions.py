"""Conversions between ROS 2 messages and m4bt's types, without Python loops over points or cells.

Messages in, m4bt types out: a malformed message is never an exception. It is dropped
(the function returns None) and counted by reason in a :class:`~m4bt.ros.drops.DropCounter`,
which also logs a throttled warning. m4bt types in, messages out: the input is m4bt's own
and is trusted.

- ``sensor_msgs/PointCloud2`` <-> ``(N, 3) float32`` (any layout with x, y, z fields)
- ``nav_msgs/OccupancyGrid`` <-> :class:`~m4bt.types.CostGrid`
- ``geometry_msgs/Pose``, ``PoseStamped``, ``nav_msgs/Odometry`` <-> :class:`~m4bt.types.Pose2D`
- (K, 2) waypoints -> ``nav_msgs/Path``
- ``geometry_msgs/Twist`` <-> :class:`~m4bt.types.Twist2D`
"""

from __future__ import annotations

import array
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseStamped, Quaternion, Twist
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from sensor_msgs.msg import PointCloud2, PointField

from m4bt.config import RosConfig
from m4bt.ros.drops import DropCounter, DropReason
from m4bt.types import CostGrid, Pose2D, Twist2D

_NORM_TOLERANCE = RosConfig.quaternion_norm_tolerance
"""Default of the ``norm_tolerance`` arguments: the configured quaternion tolerance."""

POINT_FIELD_DTYPES: Mapping[int, str] = {
    PointField.INT8: "i1",
    PointField.UINT8: "u1",
    PointField.INT16: "i2",
    PointField.UINT16: "u2",
    PointField.INT32: "i4",
    PointField.UINT32: "u4",
    PointField.FLOAT32: "f4",
    PointField.FLOAT64: "f8",
}
"""numpy type code (without byte order) of each ``sensor_msgs/PointField`` datatype."""

_XYZ = ("x", "y", "z")
_NANOSECONDS_PER_SECOND = 1_000_000_000

# Indices into the row-major 6 x 6 covariance of geometry_msgs/PoseWithCovariance and
# TwistWithCovariance, whose variables are (x, y, z, rotation about x, about y, about z).
_POSE_2D_INDICES = [0, 1, 5]
"""x, y and yaw."""
_TWIST_2D_INDICES = [0, 5]
"""Forward speed v_x and yaw rate w_z."""


# --- time -----------------------------------------------------------------------------------


def stamp_to_seconds(stamp: Time) -> float:
    """A ``builtin_interfaces/Time`` in seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def seconds_to_stamp(seconds: float) -> Time:
    """A ``builtin_interfaces/Time`` for ``seconds`` (rounded to the nanosecond)."""
    sec, nanosec = divmod(round(seconds * _NANOSECONDS_PER_SECOND), _NANOSECONDS_PER_SECOND)
    return Time(sec=int(sec), nanosec=int(nanosec))


# --- point clouds -------------------------------------------------------------------------


def pointcloud2_to_xyz(msg: PointCloud2, drops: DropCounter) -> npt.NDArray[np.float32] | None:
    """The finite points of ``msg`` as ``(N, 3) float32`` in the message's frame, or None.

    Reads x, y and z of any datatype and byte order at their offsets, whatever other
    fields, padding, ``row_step`` padding or height (organised clouds) the message has.
    Points with a non-finite coordinate are removed and counted with
    :meth:`DropCounter.drop_points`. A message without x, y, z fields, with a field that
    does not fit in ``point_step``, or whose data length is not ``row_step * height``
    (``row_step >= width * point_step``) is dropped and counted.
    """
    fields = {field.name: field for field in msg.fields}
    missing = [name for name in _XYZ if name not in fields]
    if missing:
        names = ", ".join(fields) or "none"
        drops.drop(DropReason.MISSING_XYZ_FIELDS, f"no field {', '.join(missing)} (fields: {names})")
        return None
    byte_order = ">" if msg.is_bigendian else "<"
    formats = []
    for name in _XYZ:
        field = fields[name]
        code = POINT_FIELD_DTYPES.get(field.datatype)
        if code is None or field.count < 1:
            drops.drop(
                DropReason.UNSUPPORTED_FIELD_TYPE,
                f"field {name} has datatype {field.datatype} and count {field.count}",
            )
            return None
        dtype = np.dtype(byte_order + code)
        if field.offset + dtype.itemsize > msg.point_step:
            drops.drop(
                DropReason.FIELD_OUTSIDE_POINT,
                f"field {name} at offset {field.offset} ({dtype.itemsize} bytes) exceeds "
                f"point_step {msg.point_step}",
            )
            return None
        formats.append(dtype)
    width, height, row_step = msg.width, msg.height, msg.row_step
    if row_step < width * msg.point_step or len(msg.data) != row_step * height:
        drops.drop(
            DropReason.CLOUD_SIZE_MISMATCH,
            f"{len(msg.data)} data bytes for height {height}, width {width}, "
            f"point_step {msg.point_step}, row_step {row_step}",
        )
        return None
    if width * height == 0:
        return np.empty((0, 3), dtype=np.float32)
    point_dtype = np.dtype(
        {
            "names": list(_XYZ),
            "formats": formats,
            "offsets": [fields[name].offset for name in _XYZ],
            "itemsize": msg.point_step,
        }
    )
    records = np.ndarray(
        shape=(height, width),
        dtype=point_dtype,
        buffer=np.frombuffer(msg.data, dtype=np.uint8),
        strides=(row_step, msg.point_step),
    )
    xyz = np.empty((height, width, 3), dtype=np.float32)
    for axis, name in enumerate(_XYZ):
        xyz[:, :, axis] = records[name]
    points = xyz.reshape(-1, 3)
    finite = np.isfinite(points).all(axis=1)
    kept = int(np.count_nonzero(finite))
    if kept < len(points):
        drops.drop_points(len(points) - kept)
        points = points[finite]
    return points


def xyz_to_pointcloud2(
    points: npt.ArrayLike,
    frame_id: str,
    stamp: Time,
    channels: Mapping[str, npt.ArrayLike] | None = None,
) -> PointCloud2:
    """An unorganised ``PointCloud2`` (height 1) of float32 fields x, y, z, then ``channels``.

    ``points`` is ``(N, 3)``; each channel is a length-N array (for example ``variance``
    or ``traversability``) stored as a float32 field of that name, in the given order.
    Little-endian, no padding; ``is_dense`` is True when every value is finite.
    """
    xyz = np.asarray(points, dtype=np.float32)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {xyz.shape}")
    extra = {name: np.asarray(values, dtype=np.float32) for name, values in (channels or {}).items()}
    for name, values in extra.items():
        if name in _XYZ:
            raise ValueError(f"channel name {name!r} clashes with the x, y, z fields")
        if values.shape != (len(xyz),):
            raise ValueError(f"channel {name!r} must have shape ({len(xyz)},), got {values.shape}")
    names = [*_XYZ, *extra]
    table = np.empty((len(xyz), len(names)), dtype="<f4")
    table[:, :3] = xyz
    for column, values in enumerate(extra.values(), start=3):
        table[:, column] = values
    point_step = table.itemsize * len(names)
    msg = PointCloud2()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg.height = 1
    msg.width = len(xyz)
    msg.fields = [
        PointField(name=name, offset=index * table.itemsize, datatype=PointField.FLOAT32, count=1)
        for index, name in enumerate(names)
    ]
    msg.is_bigendian = False
    msg.point_step = point_step
    msg.row_step = point_step * len(xyz)
    msg.is_dense = bool(np.isfinite(table).all())
    msg.data = array.array("B", table.tobytes())
    return msg


# --- occupancy grids ----------------------------------------------------------------------


def occupancy_grid_to_costgrid(
    msg: OccupancyGrid, drops: DropCounter, norm_tolerance: float = _NORM_TOLERANCE
) -> CostGrid | None:
    """The ``CostGrid`` of ``msg``, or None when the message is malformed (dropped and counted).

    Both use the same layout (row-major from the cell (0, 0) whose lower-left corner is the
    origin), so the cells are copied as they are. The origin must be finite and not
    rotated (identity orientation within ``norm_tolerance``), the resolution positive, the
    grid at least 1 x 1, the data exactly ``width * height`` cells of -1..100. The message's
    float32 resolution comes back as its shortest decimal (0.1, not 0.10000000149).
    """
    info = msg.info
    resolution = float(np.format_float_positional(np.float32(info.resolution)))
    if not (math.isfinite(resolution) and resolution > 0.0):
        drops.drop(DropReason.BAD_GRID_RESOLUTION, f"resolution {info.resolution}")
        return None
    position, orientation = info.origin.position, info.origin.orientation
    origin_values = (position.x, position.y, position.z, orientation.x, orientation.y, orientation.z)
    if not all(math.isfinite(value) for value in (*origin_values, orientation.w)):
        drops.drop(DropReason.BAD_GRID_ORIGIN, f"origin {_pose_text(info.origin)} is not finite")
        return None
    rotation = max(abs(orientation.x), abs(orientation.y), abs(orientation.z), abs(abs(orientation.w) - 1.0))
    if rotation > norm_tolerance:
        drops.drop(
            DropReason.BAD_GRID_ORIGIN,
            f"origin {_pose_text(info.origin)} is rotated (CostGrid is axis-aligned)",
        )
        return None
    width, height = info.width, info.height
    if width == 0 or height == 0:
        drops.drop(DropReason.EMPTY_GRID, f"{width} x {height} cells")
        return None
    if len(msg.data) != width * height:
        drops.drop(DropReason.GRID_SIZE_MISMATCH, f"{len(msg.data)} cells for {width} x {height}")
        return None
    cells = np.frombuffer(msg.data, dtype=np.int8)
    if cells.size and (int(cells.min()) < -1 or int(cells.max()) > 100):
        drops.drop(
            DropReason.COST_OUT_OF_RANGE, f"cells span {int(cells.min())}..{int(cells.max())}, not -1..100"
        )
        return None
    return CostGrid(
        data=cells.reshape(height, width).copy(),
        resolution_m=resolution,
        origin_x_m=float(position.x),
        origin_y_m=float(position.y),
    )


def costgrid_to_occupancy_grid(grid: CostGrid, frame_id: str, stamp: Time) -> OccupancyGrid:
    """An ``OccupancyGrid`` of ``grid`` in ``frame_id``, stamped (and map-loaded) at ``stamp``."""
    msg = OccupancyGrid()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    rows, cols = grid.shape
    msg.info.map_load_time = stamp
    msg.info.resolution = grid.resolution_m
    msg.info.width = cols
    msg.info.height = rows
    msg.info.origin.position.x = grid.origin_x_m
    msg.info.origin.position.y = grid.origin_y_m
    msg.info.origin.orientation.w = 1.0
    msg.data = array.array("b", np.ascontiguousarray(grid.data, dtype=np.int8).tobytes())
    return msg


# --- poses and velocities -----------------------------------------------------------------


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rotation about z, of the z-y-x Euler angles) in radians of a quaternion of any norm."""
    return math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)


def quaternion_from_yaw(yaw: float) -> Quaternion:
    """The unit quaternion of a rotation by ``yaw`` radians about z."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))


def pose_to_pose2d(pose: Pose, drops: DropCounter, norm_tolerance: float = _NORM_TOLERANCE) -> Pose2D | None:
    """x, y and yaw of a ``geometry_msgs/Pose``, or None for a non-finite pose or non-unit quaternion."""
    position, orientation = pose.position, pose.orientation
    q = (orientation.x, orientation.y, orientation.z, orientation.w)
    if not all(math.isfinite(value) for value in (position.x, position.y, position.z, *q)):
        drops.drop(DropReason.NONFINITE_POSE, f"pose {_pose_text(pose)}")
        return None
    norm = math.sqrt(sum(value * value for value in q))
    if abs(norm - 1.0) > norm_tolerance:
        drops.drop(DropReason.BAD_QUATERNION, f"quaternion norm {norm:.6g} in pose {_pose_text(pose)}")
        return None
    return Pose2D(x=float(position.x), y=float(position.y), yaw=yaw_from_quaternion(*q))


def pose_stamped_to_pose2d(
    msg: PoseStamped, drops: DropCounter, norm_tolerance: float = _NORM_TOLERANCE
) -> Pose2D | None:
    """The pose of a ``PoseStamped`` (RViz's 2D Goal Pose) in its ``header.frame_id``, or None."""
    return pose_to_pose2d(msg.pose, drops, norm_tolerance)


def pose2d_to_pose(pose: Pose2D) -> Pose:
    """A ``geometry_msgs/Pose`` at height 0 with the yaw of ``pose``."""
    msg = Pose()
    msg.position.x = pose.x
    msg.position.y = pose.y
    msg.orientation = quaternion_from_yaw(pose.yaw)
    return msg


def pose2d_to_pose_stamped(pose: Pose2D, frame_id: str, stamp: Time) -> PoseStamped:
    """A ``geometry_msgs/PoseStamped`` of ``pose`` in ``frame_id`` at ``stamp``."""
    msg = PoseStamped()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg.pose = pose2d_to_pose(pose)
    return msg


def twist_to_twist2d(msg: Twist, drops: DropCounter) -> Twist2D | None:
    """Forward speed (linear.x) and yaw rate (angular.z) of a ``Twist``, or None when not finite."""
    values = (msg.linear.x, msg.linear.y, msg.linear.z, msg.angular.x, msg.angular.y, msg.angular.z)
    if not all(math.isfinite(value) for value in values):
        drops.drop(DropReason.NONFINITE_TWIST, f"twist linear {values[:3]}, angular {values[3:]}")
        return None
    return Twist2D(v_mps=float(msg.linear.x), w_rad_s=float(msg.angular.z))


def twist2d_to_twist(twist: Twist2D) -> Twist:
    """A ``geometry_msgs/Twist`` with linear.x = v and angular.z = w, the rest zero."""
    msg = Twist()
    msg.linear.x = twist.v_mps
    msg.angular.z = twist.w_rad_s
    return msg


@dataclass(frozen=True)
class Odometry2D:
    """The planar content of a ``nav_msgs/Odometry``.

    ``pose`` is in ``frame_id`` (``odom`` or ``map``), ``twist`` in ``child_frame_id`` (the
    body). ``pose_covariance`` is 3 x 3 over (x, y, yaw) in m^2, m rad, rad^2;
    ``twist_covariance`` 2 x 2 over (v_x, w_z). A covariance is None when the message gives
    none: all zeros, -1 in its first element, or a non-finite value.
    """

    pose: Pose2D
    twist: Twist2D
    stamp_s: float
    frame_id: str
    child_frame_id: str
    pose_covariance: npt.NDArray[np.float64] | None = None
    twist_covariance: npt.NDArray[np.float64] | None = None


def odometry_to_2d(
    msg: Odometry, drops: DropCounter, norm_tolerance: float = _NORM_TOLERANCE
) -> Odometry2D | None:
    """The planar pose, velocity and covariances of an ``Odometry``, or None when malformed."""
    pose = pose_to_pose2d(msg.pose.pose, drops, norm_tolerance)
    if pose is None:
        return None
    twist = twist_to_twist2d(msg.twist.twist, drops)
    if twist is None:
        return None
    return Odometry2D(
        pose=pose,
        twist=twist,
        stamp_s=stamp_to_seconds(msg.header.stamp),
        frame_id=msg.header.frame_id,
        child_frame_id=msg.child_frame_id,
        pose_covariance=_covariance_block(msg.pose.covariance, _POSE_2D_INDICES),
        twist_covariance=_covariance_block(msg.twist.covariance, _TWIST_2D_INDICES),
    )


def odometry_from_2d(odometry: Odometry2D) -> Odometry:
    """A ``nav_msgs/Odometry`` of ``odometry``; covariances not given stay all zero (unknown)."""
    msg = Odometry()
    msg.header.frame_id = odometry.frame_id
    msg.header.stamp = seconds_to_stamp(odometry.stamp_s)
    msg.child_frame_id = odometry.child_frame_id
    msg.pose.pose = pose2d_to_pose(odometry.pose)
    msg.twist.twist = twist2d_to_twist(odometry.twist)
    if odometry.pose_covariance is not None:
        msg.pose.covariance = _covariance_6x6(odometry.pose_covariance, _POSE_2D_INDICES)
    if odometry.twist_covariance is not None:
        msg.twist.covariance = _covariance_6x6(odometry.twist_covariance, _TWIST_2D_INDICES)
    return msg


def _covariance_block(covariance: npt.ArrayLike, indices: list[int]) -> npt.NDArray[np.float64] | None:
    full = np.asarray(covariance, dtype=np.float64).reshape(6, 6)
    if not np.isfinite(full).all() or full[0, 0] == -1.0 or not full.any():
        return None
    return full[np.ix_(indices, indices)].copy()


def _covariance_6x6(block: npt.ArrayLike, indices: list[int]) -> npt.NDArray[np.float64]:
    values = np.asarray(block, dtype=np.float64)
    if values.shape != (len(indices), len(indices)):
        raise ValueError(f"covariance must be {len(indices)} x {len(indices)}, got {values.shape}")
    full = np.zeros((6, 6), dtype=np.float64)
    full[np.ix_(indices, indices)] = values
    return full.reshape(36)


def _pose_text(pose: Pose) -> str:
    p, q = pose.position, pose.orientation
    return (
        f"position ({p.x:.6g}, {p.y:.6g}, {p.z:.6g}), "
        f"orientation ({q.x:.6g}, {q.y:.6g}, {q.z:.6g}, {q.w:.6g})"
    )


def path_message(path_xy: npt.NDArray[np.float64], frame_id: str, stamp_s: float) -> Path:
    """A ``nav_msgs/Path`` of (K, 2) waypoints, each facing the next one (the last as the one before)."""
    msg = Path()
    msg.header.frame_id = frame_id
    msg.header.stamp = seconds_to_stamp(stamp_s)
    steps = np.diff(path_xy, axis=0)
    headings = np.arctan2(steps[:, 1], steps[:, 0]) if len(steps) else np.zeros(0)
    headings = np.append(headings, headings[-1] if len(headings) else 0.0)
    for (x, y), yaw in zip(path_xy, headings, strict=True):
        pose = PoseStamped()
        pose.header = msg.header
        pose.pose = pose2d_to_pose(Pose2D(float(x), float(y), float(yaw)))
        msg.poses.append(pose)
    return msg
