"""Message conversions: every layout, round trips, and each kind of malformed message."""

from __future__ import annotations

import array
import math

import numpy as np
import pytest
from geometry_msgs.msg import Pose, PoseStamped, Twist
from nav_msgs.msg import OccupancyGrid, Odometry
from sensor_msgs.msg import PointCloud2, PointField

from m4bt.clock import ManualClock
from m4bt.config import RosConfig
from m4bt.ros.conversions import (
    Odometry2D,
    costgrid_to_occupancy_grid,
    occupancy_grid_to_costgrid,
    odometry_from_2d,
    odometry_to_2d,
    pointcloud2_to_xyz,
    pose2d_to_pose,
    pose2d_to_pose_stamped,
    pose_stamped_to_pose2d,
    pose_to_pose2d,
    seconds_to_stamp,
    stamp_to_seconds,
    twist2d_to_twist,
    twist_to_twist2d,
    xyz_to_pointcloud2,
    yaw_from_quaternion,
)
from m4bt.ros.drops import DropCounter, DropReason
from m4bt.types import CostGrid, Pose2D, Twist2D

STAMP = seconds_to_stamp(12.5)


@pytest.fixture
def warnings() -> list[str]:
    return []


@pytest.fixture
def drops(warnings: list[str]) -> DropCounter:
    return DropCounter("test", ManualClock(), RosConfig().drop_warning_period_s, warnings.append)


def cloud_message(
    records: np.ndarray, fields: list[tuple[str, int, int]], *, big_endian: bool = False, row_padding: int = 0
) -> PointCloud2:
    """A PointCloud2 holding the raw bytes of the (height, width) structured array ``records``."""
    height, width = records.shape
    point_step = records.dtype.itemsize
    rows = records.view(np.uint8).reshape(height, width * point_step)
    padded = np.zeros((height, width * point_step + row_padding), dtype=np.uint8)
    padded[:, : width * point_step] = rows
    msg = PointCloud2()
    msg.height, msg.width = height, width
    msg.fields = [PointField(name=n, offset=o, datatype=t, count=1) for n, o, t in fields]
    msg.is_bigendian = big_endian
    msg.point_step = point_step
    msg.row_step = width * point_step + row_padding
    msg.data = array.array("B", padded.tobytes())
    return msg


def xyzi_records(rows: int, cols: int, order: str = "<", coordinate: str = "f4", seed: int = 1) -> np.ndarray:
    """Points with x, y, z of type ``coordinate``, an intensity and 4 bytes of padding between."""
    dtype = np.dtype(
        {
            "names": ["x", "y", "z", "intensity"],
            "formats": [order + coordinate] * 3 + [order + "f4"],
            "offsets": [
                0,
                np.dtype(coordinate).itemsize,
                2 * np.dtype(coordinate).itemsize,
                3 * np.dtype(coordinate).itemsize + 4,
            ],
            "itemsize": 3 * np.dtype(coordinate).itemsize + 12,
        }
    )
    records = np.zeros((rows, cols), dtype=dtype)
    values = np.random.default_rng(seed).uniform(-20, 20, size=(rows, cols, 4))
    for index, name in enumerate(dtype.names or ()):
        records[name] = values[:, :, index]
    return records


def xyz_of(records: np.ndarray) -> np.ndarray:
    return np.stack([records["x"], records["y"], records["z"]], axis=-1).reshape(-1, 3).astype(np.float32)


def xyzi_fields(datatype: int, size: int) -> list[tuple[str, int, int]]:
    return [
        ("x", 0, datatype),
        ("y", size, datatype),
        ("z", 2 * size, datatype),
        ("intensity", 3 * size + 4, PointField.FLOAT32),
    ]


# --- point clouds -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("order", "coordinate", "datatype"),
    [
        ("<", "f4", PointField.FLOAT32),
        (">", "f4", PointField.FLOAT32),
        ("<", "f8", PointField.FLOAT64),
        (">", "f8", PointField.FLOAT64),
    ],
)
def test_cloud_of_any_byte_order_and_float_width_gives_its_xyz(
    drops: DropCounter, order: str, coordinate: str, datatype: int
) -> None:
    records = xyzi_records(1, 500, order, coordinate)
    msg = cloud_message(
        records, xyzi_fields(datatype, np.dtype(coordinate).itemsize), big_endian=order == ">"
    )
    points = pointcloud2_to_xyz(msg, drops)
    assert points is not None
    assert points.dtype == np.float32 and points.shape == (500, 3)
    np.testing.assert_array_equal(points, xyz_of(records))
    assert drops.total == 0


def test_organised_cloud_with_row_padding_and_nans_keeps_the_finite_points(drops: DropCounter) -> None:
    records = xyzi_records(16, 64)
    records["x"][3, :] = np.nan  # a whole ring without returns
    records["z"][5, 7] = np.inf
    msg = cloud_message(records, xyzi_fields(PointField.FLOAT32, 4), row_padding=12)
    points = pointcloud2_to_xyz(msg, drops)
    expected = xyz_of(records)
    expected = expected[np.isfinite(expected).all(axis=1)]
    assert points is not None
    np.testing.assert_array_equal(points, expected)
    assert drops.points_dropped == 64 + 1
    assert drops.total == 0  # the message itself was kept


def test_fields_in_any_order_and_integer_coordinates_are_read(drops: DropCounter) -> None:
    dtype = np.dtype(
        {
            "names": ["z", "ring", "x", "y"],
            "formats": ["<i2", "u1", "<i2", "<i2"],
            "offsets": [0, 2, 4, 6],
            "itemsize": 10,
        }
    )
    records = np.zeros((1, 3), dtype=dtype)
    records["x"], records["y"], records["z"] = [1, 2, 3], [-4, -5, -6], [7, 8, 9]
    fields = [
        ("z", 0, PointField.INT16),
        ("ring", 2, PointField.UINT8),
        ("x", 4, PointField.INT16),
        ("y", 6, PointField.INT16),
    ]
    points = pointcloud2_to_xyz(cloud_message(records, fields), drops)
    assert points is not None
    np.testing.assert_array_equal(points, [[1, -4, 7], [2, -5, 8], [3, -6, 9]])


def test_empty_cloud_gives_no_points(drops: DropCounter) -> None:
    points = pointcloud2_to_xyz(xyz_to_pointcloud2(np.empty((0, 3)), "body", STAMP), drops)
    assert points is not None and points.shape == (0, 3)
    assert drops.total == 0


def test_points_round_trip_with_extra_channels(drops: DropCounter) -> None:
    xyz = np.random.default_rng(2).normal(size=(1000, 3)).astype(np.float32)
    variance = np.linspace(0, 1, 1000)
    msg = xyz_to_pointcloud2(xyz, "map", STAMP, {"variance": variance, "traversability": 1 - variance})
    assert [f.name for f in msg.fields] == ["x", "y", "z", "variance", "traversability"]
    assert msg.point_step == 20 and msg.row_step == 20_000 and msg.is_dense
    assert msg.header.frame_id == "map" and stamp_to_seconds(msg.header.stamp) == 12.5
    points = pointcloud2_to_xyz(msg, drops)
    assert points is not None
    np.testing.assert_array_equal(points, xyz)
    table = np.frombuffer(msg.data, dtype="<f4").reshape(1000, 5)
    np.testing.assert_allclose(table[:, 4], 1 - variance, rtol=1e-6)


def test_publishing_a_cloud_rejects_bad_shapes() -> None:
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        xyz_to_pointcloud2(np.zeros((4, 2)), "map", STAMP)
    with pytest.raises(ValueError, match="channel 'variance'"):
        xyz_to_pointcloud2(np.zeros((4, 3)), "map", STAMP, {"variance": np.zeros(3)})


def test_cloud_without_z_is_dropped_and_counted(drops: DropCounter, warnings: list[str]) -> None:
    records = xyzi_records(1, 10)
    msg = cloud_message(records, [("x", 0, PointField.FLOAT32), ("y", 4, PointField.FLOAT32)])
    assert pointcloud2_to_xyz(msg, drops) is None
    assert drops.count(DropReason.MISSING_XYZ_FIELDS) == 1
    assert len(warnings) == 1 and "no field z" in warnings[0]


def test_cloud_with_unknown_datatype_is_dropped(drops: DropCounter) -> None:
    msg = cloud_message(xyzi_records(1, 10), [("x", 0, 42), ("y", 4, PointField.FLOAT32), ("z", 8, 7)])
    assert pointcloud2_to_xyz(msg, drops) is None
    assert drops.count(DropReason.UNSUPPORTED_FIELD_TYPE) == 1


def test_cloud_with_a_field_past_the_point_step_is_dropped(drops: DropCounter) -> None:
    records = xyzi_records(1, 10)  # point_step 24
    fields = [("x", 0, PointField.FLOAT32), ("y", 4, PointField.FLOAT32), ("z", 20, PointField.FLOAT64)]
    assert pointcloud2_to_xyz(cloud_message(records, fields), drops) is None
    assert drops.count(DropReason.FIELD_OUTSIDE_POINT) == 1


@pytest.mark.parametrize("damage", ["truncated", "width", "row_step"])
def test_cloud_whose_data_does_not_match_its_size_is_dropped(drops: DropCounter, damage: str) -> None:
    msg = cloud_message(xyzi_records(4, 10), xyzi_fields(PointField.FLOAT32, 4))
    if damage == "truncated":
        msg.data = msg.data[:-1]
    elif damage == "width":
        msg.width = 11
    else:
        msg.row_step = msg.point_step * 9
    assert pointcloud2_to_xyz(msg, drops) is None
    assert drops.count(DropReason.CLOUD_SIZE_MISMATCH) == 1


# --- occupancy grids ----------------------------------------------------------------------


def world_grid() -> CostGrid:
    data = np.random.default_rng(3).integers(-1, 101, size=(1000, 1000), dtype=np.int8)
    return CostGrid(data, 0.1, -50.0, -50.0)


def test_costgrid_round_trips_through_occupancy_grid(drops: DropCounter) -> None:
    grid = world_grid()
    msg = costgrid_to_occupancy_grid(grid, "map", STAMP)
    assert (msg.info.width, msg.info.height) == (1000, 1000)
    assert isinstance(msg.data, array.array) and msg.data.typecode == "b"
    assert msg.info.origin.orientation.w == 1.0 and msg.header.frame_id == "map"
    back = occupancy_grid_to_costgrid(msg, drops)
    assert back is not None
    np.testing.assert_array_equal(back.data, grid.data)
    assert back.resolution_m == 0.1  # the float32 0.1 of the message comes back as 0.1
    assert (back.origin_x_m, back.origin_y_m) == (-50.0, -50.0)


def test_occupancy_grid_rows_are_y_from_the_lower_left_origin(drops: DropCounter) -> None:
    msg = OccupancyGrid()
    msg.info.width, msg.info.height, msg.info.resolution = 3, 2, 0.5
    msg.info.origin.position.x, msg.info.origin.position.y = 10.0, 20.0
    msg.info.origin.orientation.w = 1.0
    msg.data = array.array("b", [0, 1, 2, 3, 4, 100])  # row-major: the second row is y in [20.5, 21)
    grid = occupancy_grid_to_costgrid(msg, drops)
    assert grid is not None and grid.shape == (2, 3)
    assert grid.data[grid.world_to_cell(11.3, 20.7)] == 100
    assert grid.cell_to_world(0, 0) == (10.25, 20.25)


@pytest.mark.parametrize(
    ("damage", "reason"),
    [
        ("short_data", DropReason.GRID_SIZE_MISMATCH),
        ("wrong_width", DropReason.GRID_SIZE_MISMATCH),
        ("zero_resolution", DropReason.BAD_GRID_RESOLUTION),
        ("nan_resolution", DropReason.BAD_GRID_RESOLUTION),
        ("nan_origin", DropReason.BAD_GRID_ORIGIN),
        ("rotated_origin", DropReason.BAD_GRID_ORIGIN),
        ("cost_101", DropReason.COST_OUT_OF_RANGE),
        ("cost_minus_2", DropReason.COST_OUT_OF_RANGE),
        ("zero_by_zero", DropReason.EMPTY_GRID),
        ("zero_height", DropReason.EMPTY_GRID),
    ],
)
def test_malformed_occupancy_grid_is_dropped_and_counted(
    drops: DropCounter, damage: str, reason: DropReason
) -> None:
    msg = costgrid_to_occupancy_grid(CostGrid(np.zeros((20, 30), np.int8), 0.1, 0.0, 0.0), "map", STAMP)
    if damage == "short_data":
        msg.data = msg.data[:-30]
    elif damage == "wrong_width":
        msg.info.width = 31
    elif damage == "zero_resolution":
        msg.info.resolution = 0.0
    elif damage == "nan_resolution":
        msg.info.resolution = math.nan
    elif damage == "nan_origin":
        msg.info.origin.position.y = math.nan
    elif damage == "rotated_origin":
        msg.info.origin.orientation.z, msg.info.origin.orientation.w = math.sin(0.2), math.cos(0.2)
    elif damage == "cost_101":
        msg.data[17] = 101
    elif damage == "zero_by_zero":
        msg.info.width, msg.info.height, msg.data = 0, 0, []
    elif damage == "zero_height":
        msg.info.height, msg.data = 0, []
    else:
        msg.data[17] = -2
    assert occupancy_grid_to_costgrid(msg, drops) is None
    assert drops.counts == {reason.value: 1}


# --- poses and velocities -----------------------------------------------------------------


@pytest.mark.parametrize("yaw", [0.0, 0.5, -2.0, math.pi - 1e-9, -math.pi / 2])
def test_pose2d_round_trips_through_pose_and_pose_stamped(drops: DropCounter, yaw: float) -> None:
    pose = Pose2D(1.5, -2.25, yaw)
    back = pose_to_pose2d(pose2d_to_pose(pose), drops)
    assert back is not None
    assert (back.x, back.y) == (1.5, -2.25) and back.yaw == pytest.approx(yaw, abs=1e-12)
    stamped = pose2d_to_pose_stamped(pose, "map", STAMP)
    assert stamped.header.frame_id == "map"
    assert pose_stamped_to_pose2d(stamped, drops) == back


def test_yaw_of_a_tilted_quaternion_is_its_heading() -> None:
    # Roll 0.3 about x, then yaw 1.2 about z: q = q_z(1.2) * q_x(0.3).
    cz, sz, cx, sx = math.cos(0.6), math.sin(0.6), math.cos(0.15), math.sin(0.15)
    assert yaw_from_quaternion(cz * sx, sz * sx, sz * cx, cz * cx) == pytest.approx(1.2)


def test_slightly_unnormalised_quaternion_is_accepted(drops: DropCounter) -> None:
    msg = Pose()
    msg.orientation.z, msg.orientation.w = 0.0, 1.0 + RosConfig().quaternion_norm_tolerance / 2
    assert pose_to_pose2d(msg, drops) == Pose2D(0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("field", "value", "reason"),
    [
        ("position.x", math.nan, DropReason.NONFINITE_POSE),
        ("position.z", math.inf, DropReason.NONFINITE_POSE),
        ("orientation.w", math.nan, DropReason.NONFINITE_POSE),
        ("orientation.w", 0.0, DropReason.BAD_QUATERNION),  # the all-zero quaternion
        ("orientation.w", 2.0, DropReason.BAD_QUATERNION),
    ],
)
def test_malformed_pose_is_dropped_and_counted(
    drops: DropCounter, field: str, value: float, reason: DropReason
) -> None:
    msg = PoseStamped()
    part, name = field.split(".")
    setattr(getattr(msg.pose, part), name, value)
    assert pose_stamped_to_pose2d(msg, drops) is None
    assert drops.counts == {reason.value: 1}


def test_twist_round_trips(drops: DropCounter) -> None:
    msg = twist2d_to_twist(Twist2D(0.4, -0.7))
    assert (msg.linear.x, msg.angular.z, msg.linear.y) == (0.4, -0.7, 0.0)
    assert twist_to_twist2d(msg, drops) == Twist2D(0.4, -0.7)


def test_nonfinite_twist_is_dropped(drops: DropCounter) -> None:
    msg = Twist()
    msg.angular.z = math.nan
    assert twist_to_twist2d(msg, drops) is None
    assert drops.count(DropReason.NONFINITE_TWIST) == 1


def test_odometry_round_trips_with_covariances(drops: DropCounter) -> None:
    odometry = Odometry2D(
        pose=Pose2D(3.0, 4.0, 0.25),
        twist=Twist2D(0.3, 0.1),
        stamp_s=100.25,
        frame_id="odom",
        child_frame_id="base_link",
        pose_covariance=np.array([[0.01, 0.002, 0.0], [0.002, 0.02, 0.001], [0.0, 0.001, 0.05]]),
        twist_covariance=np.diag([0.001, 0.004]),
    )
    msg = odometry_from_2d(odometry)
    covariance = np.asarray(msg.pose.covariance).reshape(6, 6)
    assert covariance[0, 1] == 0.002 and covariance[5, 5] == 0.05 and covariance[2, 2] == 0.0
    back = odometry_to_2d(msg, drops)
    assert back is not None
    assert back.frame_id == "odom" and back.child_frame_id == "base_link" and back.stamp_s == 100.25
    assert back.pose.x == 3.0 and back.pose.yaw == pytest.approx(0.25) and back.twist == Twist2D(0.3, 0.1)
    assert back.pose_covariance is not None and back.twist_covariance is not None
    np.testing.assert_array_equal(back.pose_covariance, odometry.pose_covariance)
    np.testing.assert_array_equal(back.twist_covariance, odometry.twist_covariance)


def test_odometry_without_covariance_gives_none(drops: DropCounter) -> None:
    msg = Odometry()
    msg.twist.covariance[0] = -1.0  # "not given"
    odometry = odometry_to_2d(msg, drops)
    assert odometry is not None
    assert odometry.pose_covariance is None and odometry.twist_covariance is None


@pytest.mark.parametrize(
    ("damage", "reason"),
    [
        ("nan_pose", DropReason.NONFINITE_POSE),
        ("bad_quaternion", DropReason.BAD_QUATERNION),
        ("nan_twist", DropReason.NONFINITE_TWIST),
    ],
)
def test_malformed_odometry_is_dropped(drops: DropCounter, damage: str, reason: DropReason) -> None:
    msg = Odometry()
    if damage == "nan_pose":
        msg.pose.pose.position.y = math.nan
    elif damage == "bad_quaternion":
        msg.pose.pose.orientation.w = 0.5
    else:
        msg.twist.twist.linear.x = math.inf
    assert odometry_to_2d(msg, drops) is None
    assert drops.counts == {reason.value: 1}


def test_stamps_convert_to_seconds_and_back() -> None:
    stamp = seconds_to_stamp(1_700_000_000.123456789)
    assert stamp.sec == 1_700_000_000
    assert abs(stamp.nanosec - 123_456_789) < 300  # float64 resolves 0.24 us at 1.7e9 s
    assert stamp_to_seconds(seconds_to_stamp(2.75)) == 2.75
    assert seconds_to_stamp(0.9999999999).sec == 1
