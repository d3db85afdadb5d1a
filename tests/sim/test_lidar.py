"""The simulated MID-360: field of view, mount, exact ray casting, noise, lost beams, body frame."""

import dataclasses
import math

import numpy as np
import pytest

from m4bt.config import RobotConfig, SimConfig
from m4bt.hardware.interfaces import PointCloudFrame
from m4bt.sim.lidar import BodyAttitude, Mid360, cast_rays, level_frame, mount_rotation
from m4bt.sim.terrain import Box, Terrain
from m4bt.types import Pose2D

CONFIG = SimConfig()
ROBOT = RobotConfig()


def test_beams_cover_the_datasheet_field_and_never_repeat() -> None:
    lidar = Mid360(CONFIG, ROBOT)
    first = lidar.beam_directions(20_000)
    second = lidar.beam_directions(20_000)
    elevation = np.degrees(np.arcsin(first[:, 2]))
    assert elevation.min() >= -7.0 - 1e-9 and elevation.max() <= 52.0 + 1e-9
    assert np.allclose(np.linalg.norm(first, axis=1), 1.0)
    azimuth = np.degrees(np.arctan2(first[:, 1], first[:, 0]))
    assert np.histogram(azimuth, bins=12)[0].min() > 20_000 / 12 * 0.9  # all around, evenly
    # Solid-angle uniform: the sine of the elevation is uniform.
    counts = np.histogram(first[:, 2], bins=10)[0]
    assert counts.min() > 0.9 * counts.max()
    nearest = np.min(np.linalg.norm(second[:200, None, :] - first[None, :, :], axis=2), axis=1)
    assert nearest.min() > 1e-6  # the next scan fires other directions


def test_mount_is_inverted_and_tilted_30_degrees_forward() -> None:
    rotation = mount_rotation(ROBOT)
    axis = rotation @ np.array([0.0, 0.0, 1.0])  # the sensor's up, now pointing down and forward
    assert axis == pytest.approx([math.sin(math.radians(30)), 0.0, -math.cos(math.radians(30))])
    assert np.allclose(rotation @ rotation.T, np.eye(3)) and np.linalg.det(rotation) == pytest.approx(1.0)
    sideways = mount_rotation(dataclasses.replace(ROBOT, lidar_tilt_direction_rad=math.pi / 2))
    assert sideways @ np.array([0.0, 0.0, 1.0]) == pytest.approx([0.0, 0.5, -math.cos(math.radians(30))])


def test_ray_casting_is_exact_on_floors_and_walls() -> None:
    terrain = Terrain.flat(6.0, 6.0, 0.02).apply([Box(1.25, 0.0, 0.5, 1.0, 0.5)])  # wall face at x = 1.0
    down45 = np.array([[math.sqrt(0.5), 0.0, -math.sqrt(0.5)]])
    assert cast_rays(terrain, (-2.0, 0.0, 1.0), down45, 40.0)[0] == pytest.approx(math.sqrt(2.0))
    level = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    ranges = cast_rays(terrain, (0.0, 0.0, 0.3), level, 40.0)
    assert ranges[0] == pytest.approx(1.0)  # the box's wall
    assert np.isnan(ranges[1])  # level, toward the terrain's edge: nothing within the grid
    assert ranges[2] == pytest.approx(0.3)  # straight down
    assert np.isnan(ranges[3])  # the sky
    onto_top = np.array([[0.8, 0.0, -0.6]])  # from above the box, down onto its top at z = 0.5
    assert cast_rays(terrain, (0.0, 0.0, 1.4), onto_top, 40.0)[0] == pytest.approx(1.5)
    assert np.isnan(cast_rays(terrain, (-2.0, 0.0, 1.0), down45, 1.0)[0])  # beyond the range limit
    outside = cast_rays(terrain, (-3.5, 0.0, 1.0), down45, 40.0)  # enters the grid from outside
    assert outside[0] == pytest.approx(math.sqrt(2.0))


def test_scan_of_a_floor_is_in_the_body_frame_with_range_noise() -> None:
    terrain = Terrain.flat(12.0, 12.0, 0.02)
    lidar = Mid360(CONFIG, ROBOT, seed=1)
    frame = lidar.scan(terrain, Pose2D(1.0, -2.0, 0.7), stamp_s=3.5)
    assert (
        isinstance(frame, PointCloudFrame) and frame.stamp_s == 3.5 and frame.pose == Pose2D(1.0, -2.0, 0.7)
    )
    assert frame.points.dtype == np.float32 and frame.points.ndim == 2 and frame.points.shape[1] == 3
    assert frame.sensor_origin == pytest.approx((0.0, 0.0, 0.35))
    assert frame.points.shape[0] + lidar.last_lost == CONFIG.lidar_points_per_scan
    assert 0.4 < frame.points.shape[0] / CONFIG.lidar_points_per_scan < 0.9  # the upward beams are lost
    # Body frame: the floor is z = 0 whatever the pose, up to the 2 cm range noise.
    z = frame.points[:, 2].astype(np.float64)
    assert abs(z.mean()) < 0.002 and z.std() < 0.02
    origin = np.array(frame.sensor_origin)
    rays = frame.points - origin
    ranges = np.linalg.norm(rays, axis=1)
    true_ranges = origin[2] / (-rays[:, 2] / ranges)
    noise = ranges - true_ranges
    assert noise.std() == pytest.approx(CONFIG.lidar_range_noise_m, rel=0.15)
    assert ranges.min() >= CONFIG.lidar_min_range_m
    # The forward-tilted mount sees the ground far ahead and near behind.
    ahead = frame.points[(np.abs(frame.points[:, 1]) < 0.1) & (frame.points[:, 0] > 0)]
    assert ahead[:, 0].min() > 0.5 and ahead[:, 0].max() > 3.0


def test_a_tilted_body_sees_the_floor_tilted_and_a_box_at_its_height() -> None:
    terrain = Terrain.flat(12.0, 12.0, 0.02).apply([Box(1.5, 0.0, 0.6, 2.0, 0.25)])
    frame = Mid360(CONFIG, ROBOT, seed=2).scan(terrain, Pose2D(0.0, 0.0, 0.0), 0.0)
    on_top = frame.points[(np.abs(frame.points[:, 0] - 1.5) < 0.25) & (np.abs(frame.points[:, 1]) < 0.9)]
    assert len(on_top) > 50 and np.median(on_top[:, 2]) == pytest.approx(0.25, abs=0.01)
    pitched = Mid360(CONFIG, ROBOT, seed=2).scan(
        Terrain.flat(12.0, 12.0, 0.02), Pose2D(0.0, 0.0, 0.0), 0.0, pitch_rad=0.1
    )
    # Nose down by 0.1 rad: the floor ahead rises in the body frame by x tan(0.1).
    ahead = pitched.points[(pitched.points[:, 0] > 1.0) & (np.abs(pitched.points[:, 1]) < 0.5)]
    slope = np.polyfit(ahead[:, 0], ahead[:, 2], 1)[0]
    assert slope == pytest.approx(math.tan(0.1), abs=0.01)


def test_a_levelled_scan_of_a_tilted_body_maps_the_floor_flat() -> None:
    """Perception fuses the level frame: the body frame of a tilted robot puts the floor 2 m away
    ~10 cm too low, which the network reads as a drop (phantom obstacles across free corridors)."""
    terrain = Terrain.flat(12.0, 12.0, 0.02)
    attitude = BodyAttitude(roll_rad=0.02, pitch_rad=-0.05, z_m=0.015)  # a wheel on a plank
    body = Mid360(CONFIG, ROBOT, seed=4).scan(
        terrain, Pose2D(0.0, 0.0, 0.0), 0.0, base_z_m=0.015, roll_rad=0.02, pitch_rad=-0.05
    )
    level = level_frame(body, attitude)
    far = np.hypot(body.points[:, 0], body.points[:, 1]) > 2.0
    assert np.median(body.points[far & (body.points[:, 0] > 0), 2]) < -0.08
    assert abs(float(np.median(level.points[far, 2]))) < 0.005
    assert level.ground_z_m == 0.015 and level.stamp_s == body.stamp_s and level.pose == body.pose
    mount_z = ROBOT.lidar_mount_xyz_m[2]
    assert level.sensor_origin[2] == pytest.approx(
        0.015 + mount_z * math.cos(0.02) * math.cos(0.05), abs=1e-6
    )
