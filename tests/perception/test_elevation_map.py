"""The elevation map: geometry, fusion against a plain-loop Kalman reference, and bad input."""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from benchmarks.perception_reference import SequentialKalmanReference, synthetic_scan
from m4bt.config import ElevationMapConfig, M4Config
from m4bt.perception.elevation_map import ElevationMap, ScanStats, _after_shift, _shift_in_place
from m4bt.perception.traversability import TraversabilityEstimator
from m4bt.sim.lidar import Mid360
from m4bt.sim.terrain import FloorNoise, Terrain
from m4bt.types import Pose2D

SENSOR = (0.1, 0.0, 0.3)
BACKENDS = ("numba", "torch")


def make_map(backend: str = "numba", **changes: Any) -> ElevationMap:
    config = dataclasses.replace(ElevationMapConfig(fusion_backend=backend), **changes)
    return ElevationMap(config, device="cpu")


def box_terrain(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Floor with a 0.3 m box over x in [1.0, 1.6), y in [-0.4, 0.4)."""
    return np.where((x >= 1.0) & (x < 1.6) & (y >= -0.4) & (y < 0.4), 0.3, 0.0)


def assert_accounted(stats: ScanStats) -> None:
    """Every point offered lands in exactly one count."""
    assert stats.received == (
        stats.subsampled
        + stats.dropped_rejected_scan
        + stats.dropped_nonfinite
        + stats.dropped_voxel
        + stats.dropped_too_close
        + stats.dropped_out_of_map
        + stats.dropped_height_band
        + stats.outliers
        + stats.fused
    )


def assert_map_valid(elevation_map: ElevationMap) -> None:
    """Known cells have finite height and positive finite variance; unknown cells are NaN in both."""
    elevation, variance = elevation_map.elevation, elevation_map.variance
    known = elevation_map.valid
    assert torch.isfinite(elevation[known]).all()
    assert torch.isfinite(variance[known]).all() and (variance[known] > 0).all()
    assert torch.isnan(variance[~known]).all()
    assert not torch.isinf(elevation).any()


def single_point_cloud(x: float, y: float, z: float) -> np.ndarray:
    return np.array([[x, y, z]], dtype=np.float32)


# ------------------------------------------------------------------------------------ geometry
def test_map_is_centred_on_the_robot_cell_with_a_lattice_origin() -> None:
    elevation_map = make_map()
    assert elevation_map.cells == 125
    assert not elevation_map.valid.any()
    elevation_map.update(single_point_cloud(0.0, 0.0, 0.0), SENSOR, Pose2D(1.013, -2.05, 0.0), 0.0)
    assert elevation_map.world_to_cell(1.013, -2.05) == (62, 62)
    origin_x, origin_y = elevation_map.grid_origin
    assert origin_x == pytest.approx((math.floor(1.013 / 0.04) - 62) * 0.04)
    assert origin_y == pytest.approx((math.floor(-2.05 / 0.04) - 62) * 0.04)
    assert elevation_map.cell_to_world(62, 62) == pytest.approx((25 * 0.04 + 0.02, -52 * 0.04 + 0.02))
    assert elevation_map.center_xy == pytest.approx(elevation_map.cell_to_world(62, 62))
    # The point under the robot landed in the robot's cell, row = y and column = x.
    assert bool(elevation_map.valid[62, 62]) and int(elevation_map.valid.sum()) == 1


def test_body_points_are_rotated_by_yaw_and_translated() -> None:
    elevation_map = make_map()
    pose = Pose2D(0.5, 0.5, math.pi / 2)
    elevation_map.update(single_point_cloud(1.0, 0.0, 0.2), SENSOR, pose, 0.0)  # 1 m ahead = +y in map
    row, col = elevation_map.world_to_cell(0.5, 1.5)
    assert float(elevation_map.elevation[row, col]) == pytest.approx(0.2)


# ------------------------------------------------------------------------------------- fusion
def test_first_observation_initialises_the_cell() -> None:
    elevation_map = make_map()
    stats = elevation_map.update(single_point_cloud(1.0, 0.0, 0.05), SENSOR, Pose2D(0, 0, 0), 3.0)
    row, col = elevation_map.world_to_cell(1.0, 0.0)
    distance_sq = (1.0 - SENSOR[0]) ** 2 + SENSOR[1] ** 2 + (0.05 - SENSOR[2]) ** 2
    assert float(elevation_map.elevation[row, col]) == pytest.approx(0.05)
    assert float(elevation_map.variance[row, col]) == pytest.approx(0.002 * distance_sq, rel=1e-6)
    assert float(elevation_map.last_update_s[row, col]) == 3.0
    assert (stats.fused, stats.cells_updated) == (1, 1)


@pytest.mark.parametrize("backend", BACKENDS)
def test_fusion_equals_sequential_kalman_updates(backend: str) -> None:
    """Moving robot, a box (outliers), a variance inflation and 2 % bad points, against the plain loop."""
    rng = np.random.default_rng(7)
    elevation_map = make_map(backend)
    reference = SequentialKalmanReference(elevation_map.config)
    outliers = 0
    for scan in range(14):
        pose = Pose2D(0.05 * scan, -0.02 * scan, 0.1 * scan)
        stamp_s = 1.0 * scan  # 10 s apart from the first: one time-based inflation
        terrain = box_terrain if scan >= 6 else (lambda x, y: np.zeros_like(x))
        points = synthetic_scan(rng, pose, terrain, points=4_000, height_noise_m=0.01)
        points[rng.random(len(points)) < 0.02] = np.nan
        stats = elevation_map.update(points, SENSOR, pose, stamp_s)
        reference.update(points, SENSOR, pose, stamp_s)
        assert_accounted(stats)
        outliers += stats.outliers
    assert outliers > 0 and elevation_map.totals.variance_inflations == 1
    assert elevation_map.totals.recentred > 0
    ref_elevation, ref_variance = reference.layers()
    known = elevation_map.valid.numpy()
    np.testing.assert_array_equal(known, ~np.isnan(ref_elevation))
    assert np.abs(elevation_map.elevation.numpy()[known] - ref_elevation[known]).max() <= 1e-5
    assert np.abs(elevation_map.variance.numpy()[known] - ref_variance[known]).max() <= 1e-5


def test_backends_agree() -> None:
    rng = np.random.default_rng(3)
    maps = [make_map(backend) for backend in BACKENDS]
    for scan in range(5):
        pose = Pose2D(0.07 * scan, 0.0, 0.0)
        points = synthetic_scan(rng, pose, box_terrain, points=3_000)
        stats = [m.update(points, SENSOR, pose, 0.1 * scan) for m in maps]
        assert stats[0] == stats[1]
    np.testing.assert_allclose(
        maps[0].elevation.numpy(), maps[1].elevation.numpy(), atol=1e-6, equal_nan=True
    )
    np.testing.assert_allclose(maps[0].variance.numpy(), maps[1].variance.numpy(), rtol=1e-5, equal_nan=True)


def test_outlier_is_counted_and_inflates_the_variance_only() -> None:
    elevation_map = make_map()
    floor = np.array([[1.0, 0.0, 0.0]] * 50, dtype=np.float32)
    elevation_map.update(floor, SENSOR, Pose2D(0, 0, 0), 0.0)
    row, col = elevation_map.world_to_cell(1.0, 0.0)
    variance_before = float(elevation_map.variance[row, col])
    stats = elevation_map.update(np.array([[1.0, 0.0, 0.4]] * 3, np.float32), SENSOR, Pose2D(0, 0, 0), 0.1)
    assert (stats.outliers, stats.fused) == (3, 0)
    assert float(elevation_map.elevation[row, col]) == pytest.approx(0.0, abs=1e-7)
    assert float(elevation_map.variance[row, col]) == pytest.approx(
        variance_before + 3 * elevation_map.config.outlier_variance_m2, rel=1e-5
    )


def box_cells_holding_the_box(outlier_variance_m2: float) -> list[float]:
    """Fraction of the box's cells within 5 cm of its top after each of 3 scans, on a settled floor."""
    rng = np.random.default_rng(11)
    elevation_map = make_map(outlier_variance_m2=outlier_variance_m2)
    pose = Pose2D(0.0, 0.0, 0.0)
    for scan in range(30):  # a well-observed floor: tiny variances
        elevation_map.update(synthetic_scan(rng, pose), SENSOR, pose, 0.1 * scan)
    row0, col0 = elevation_map.world_to_cell(1.02, -0.38)
    row1, col1 = elevation_map.world_to_cell(1.58, 0.38)
    assert np.abs(elevation_map.elevation.numpy()[row0 : row1 + 1, col0 : col1 + 1]).max() < 0.03
    fractions = []
    for scan in range(1, 4):  # about 2.7 points per cell per scan
        cloud = synthetic_scan(rng, pose, box_terrain, points=60_000)
        elevation_map.update(cloud, SENSOR, pose, 3.0 + 0.1 * scan)
        box = elevation_map.elevation.numpy()[row0 : row1 + 1, col0 : col1 + 1]
        fractions.append(float(np.mean(np.abs(box - 0.3) < 0.05)))
    return fractions


def test_an_obstacle_that_moved_in_wins_within_a_few_scans() -> None:
    fractions = box_cells_holding_the_box(ElevationMapConfig().outlier_variance_m2)
    assert fractions[-1] >= 0.95


def test_without_outlier_inflation_the_old_floor_would_stay() -> None:
    assert box_cells_holding_the_box(0.0)[-1] < 0.05


def test_time_based_variance_inflation_at_the_configured_rate() -> None:
    elevation_map = make_map()
    elevation_map.update(single_point_cloud(1.0, 0.0, 0.0), SENSOR, Pose2D(0, 0, 0), 100.0)
    row, col = elevation_map.world_to_cell(1.0, 0.0)
    initial = float(elevation_map.variance[row, col])
    elevation_map.update(single_point_cloud(-1.0, 0.0, 0.0), SENSOR, Pose2D(0, 0, 0), 109.0)  # < 10 s
    assert float(elevation_map.variance[row, col]) == pytest.approx(initial)
    stats = elevation_map.update(single_point_cloud(-1.0, 0.5, 0.0), SENSOR, Pose2D(0, 0, 0), 112.5)
    assert stats.variance_inflations == 1
    assert float(elevation_map.variance[row, col]) == pytest.approx(
        initial + elevation_map.config.time_variance_m2_per_s * 12.5, rel=1e-5
    )
    faster = make_map(variance_inflation_rate_hz=1.0)
    faster.update(single_point_cloud(1.0, 0.0, 0.0), SENSOR, Pose2D(0, 0, 0), 0.0)
    assert faster.update(np.empty((0, 3), np.float32), SENSOR, Pose2D(0, 0, 0), 1.0).variance_inflations == 1


def test_recentring_shifts_by_whole_cells_and_new_cells_are_unknown() -> None:
    rng = np.random.default_rng(5)
    elevation_map = make_map()
    elevation_map.update(synthetic_scan(rng, Pose2D(0, 0, 0), box_terrain), SENSOR, Pose2D(0, 0, 0), 0.0)
    before = elevation_map.elevation.clone()
    pose = Pose2D(3 * 0.04 + 0.01, -2 * 0.04 + 0.01, 0.0)  # three cells in +x, two in -y
    stats = elevation_map.update(np.empty((0, 3), np.float32), SENSOR, pose, 0.1)
    assert stats.recentred == 1
    after = elevation_map.elevation
    torch.testing.assert_close(after[2:, :-3], before[:-2, 3:], equal_nan=True)  # no blur
    assert torch.isnan(after[:, -3:]).all() and torch.isnan(after[:2, :]).all()
    assert torch.isnan(elevation_map.last_update_s[:, -3:]).all()


@pytest.mark.parametrize("shift", [(1, 0), (0, -1), (3, -2), (-4, 5), (0, 0), (9, 9)])
def test_the_map_moves_in_place_as_a_roll_would(shift: tuple[int, int]) -> None:
    """The recentring's copy in place gives the layers (and the change record) of a roll and
    its fix-up, for moves along either axis, both signs and both at once."""
    rng = np.random.default_rng(1)
    layers = rng.random((2, 10, 10)).astype(np.float32)
    changed = rng.random((10, 10)) > 0.5
    for original in (layers, changed):
        rolled = np.roll(original, (-shift[0], -shift[1]), axis=(-2, -1))
        _after_shift(rolled, *shift)
        moved = original.copy()
        _shift_in_place(moved, *shift)
        _after_shift(moved, *shift)
        np.testing.assert_array_equal(moved, rolled)


@pytest.mark.parametrize("backend", BACKENDS)
def test_change_record_holds_every_cell_whose_elevation_changed(backend: str) -> None:
    """take_changed: all cells at first; then the cells a scan changed, and after a shift the
    cells along the side that left the map."""
    rng = np.random.default_rng(4)
    elevation_map = make_map(backend, robot_ground_radius_m=0.2)
    assert bool(elevation_map.take_changed().all())
    assert not bool(elevation_map.take_changed().any())
    pose = Pose2D(0.0, 0.0, 0.0)
    before = elevation_map.elevation.clone()
    elevation_map.update(synthetic_scan(rng, pose, box_terrain, points=3_000), SENSOR, pose, 0.0)
    after = elevation_map.elevation
    differs = ~((before == after) | (torch.isnan(before) & torch.isnan(after)))
    changed = elevation_map.take_changed()
    assert int(differs.sum()) > 500 and torch.equal(changed, differs)
    shifted = Pose2D(3 * 0.04 + 0.01, -2 * 0.04 + 0.01, 0.0)  # three cells in +x, two in -y
    elevation_map.update(np.empty((0, 3), np.float32), SENSOR, shifted, 0.1)
    changed = elevation_map.take_changed()
    expected = torch.zeros_like(changed)
    expected[:, :3] = True  # the columns that left were on the -x side
    expected[:2, :] = False  # rows that came into view
    expected[-2:, :] = True  # the rows that left were on the +y side
    row, col = elevation_map.world_to_cell(shifted.x, shifted.y)
    expected[row - 6 : row + 7, col - 6 : col + 7] |= changed[row - 6 : row + 7, col - 6 : col + 7]
    assert torch.equal(changed, expected)
    assert bool(changed[row, col])  # the robot's ground


@pytest.mark.parametrize("backend", BACKENDS)
def test_robot_ground_marks_the_cells_under_the_robot(backend: str) -> None:
    elevation_map = make_map(backend, robot_ground_radius_m=0.3, robot_ground_variance_m2=1e-4)
    pose = Pose2D(1.01, 2.02, 0.5)
    # A point 0.1 m high right beside the robot, inside the radius: the robot stands there, so
    # the ground under it wins (a point under the body is the body's own, or noise).
    beside = np.array([[0.2, 0.0, 0.1], [1.5, 0.0, 0.2]], dtype=np.float32)
    elevation_map.update(beside, SENSOR, pose, 1.0)
    layers = elevation_map.snapshot()
    cols = layers.origin_x_m + (np.arange(elevation_map.cells) + 0.5) * layers.resolution_m
    rows = layers.origin_y_m + (np.arange(elevation_map.cells) + 0.5) * layers.resolution_m
    distance = np.hypot(cols[None, :] - pose.x, rows[:, None] - pose.y)
    under = distance <= 0.3
    assert np.all(layers.valid[under]) and np.all(layers.elevation_m[under] == 0.0)
    assert np.all(layers.variance_m2[under] == pytest.approx(1e-4))
    assert np.all(layers.last_update_s[under] == 1.0)
    # Outside the radius only the far point is known.
    assert int(layers.valid[~under].sum()) == 1
    assert float(np.nanmax(layers.elevation_m[~under])) == pytest.approx(0.2)
    # A rejected scan marks nothing; with the default radius 0 nothing is marked at all.
    elevation_map.update(beside, SENSOR, Pose2D(3.0, 2.0, 0.0), 0.5)
    assert int(elevation_map.valid.sum()) == int(layers.valid.sum())
    plain = make_map(backend)
    plain.update(np.zeros((0, 3), dtype=np.float32), SENSOR, pose, 1.0)
    assert int(plain.valid.sum()) == 0


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_robot_s_ground_meets_the_mapped_floor_round_it_without_a_step(backend: str) -> None:
    """A wheel up on a stone lifts the base 1.5 cm above a floor that slopes 5 % in x: the disc
    under the robot follows the floor mapped round it (a rim the network would read as an
    obstacle ring otherwise), and a box beside the robot does not tilt it."""
    elevation_map = make_map(backend, robot_ground_radius_m=0.3)
    pose = Pose2D(0.0, 0.0, 0.0)
    x, y = np.meshgrid(np.arange(-0.7, 0.7, 0.02), np.arange(-0.7, 0.7, 0.02))
    floor = np.stack([x.ravel(), y.ravel(), 0.05 * x.ravel()], axis=1)
    box = np.array([[0.42, 0.0, 0.3], [0.44, 0.04, 0.3], [0.42, -0.04, 0.3]])
    cloud = np.vstack([floor, box]).astype(np.float32)
    elevation_map.update(cloud, SENSOR, pose, 1.0, ground_z_m=0.015)
    layers = elevation_map.snapshot()
    cols = layers.origin_x_m + (np.arange(elevation_map.cells) + 0.5) * layers.resolution_m
    rows = layers.origin_y_m + (np.arange(elevation_map.cells) + 0.5) * layers.resolution_m
    under = np.hypot(cols[None, :] - pose.x, rows[:, None] - pose.y) <= 0.3
    expected = np.broadcast_to(0.05 * cols[None, :], under.shape)[under]
    assert np.abs(layers.elevation_m[under] - expected).max() < 2e-3
    # Nothing mapped round it: the frame's height.
    bare = make_map(backend, robot_ground_radius_m=0.3)
    bare.update(np.zeros((0, 3), np.float32), SENSOR, pose, 1.0, ground_z_m=0.015)
    row, col = bare.world_to_cell(pose.x, pose.y)
    assert float(bare.elevation[row, col]) == pytest.approx(0.015)


@pytest.mark.parametrize("backend", BACKENDS)
def test_an_obstacle_mapped_beside_the_robot_outlives_its_ground_disc(backend: str) -> None:
    """The foot of a 0.3 m wall 0.34 m from the robot's centre, mapped from afar, keeps its height
    when the robot stands beside it (beyond the inner radius, higher than the body clears); a
    0.1 m stone there, and a tall cell within the inner radius, become the robot's ground."""
    elevation_map = make_map(backend, robot_ground_radius_m=0.4)
    far = Pose2D(-2.0, 0.0, 0.0)
    floor_x, floor_y = np.meshgrid(np.arange(-0.8, 0.8, 0.04), np.arange(-0.8, 0.8, 0.04))
    floor = np.stack([floor_x.ravel(), floor_y.ravel(), np.zeros(floor_x.size)], axis=1)
    wall = np.array([[0.0, -0.34, 0.3], [0.04, -0.34, 0.3], [-0.04, -0.34, 0.3]])
    stone = np.array([[0.0, 0.34, 0.1]])
    tall_inside = np.array([[0.2, 0.0, 0.3]])
    cloud = np.vstack([floor, wall, stone, tall_inside]).astype(np.float32)
    elevation_map.update(cloud - [far.x, 0.0, 0.0], SENSOR, far, 1.0)  # seen from 2 m away
    elevation_map.update(np.zeros((0, 3), np.float32), SENSOR, Pose2D(0.0, 0.0, 0.0), 2.0)

    def height(x: float, y: float) -> float:
        row, col = elevation_map.world_to_cell(x, y)
        return float(elevation_map.elevation[row, col])

    assert height(0.0, -0.34) == pytest.approx(0.3, abs=0.01)  # the wall's foot
    assert height(0.0, 0.34) == pytest.approx(0.0, abs=0.01)  # the stone: ground
    assert height(0.2, 0.0) == pytest.approx(0.0, abs=0.01)  # under the body: ground


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_ground_under_the_robot_and_the_height_band_follow_its_height(backend: str) -> None:
    """On top of a 0.3 m ramp the level frame's heights are the map's: the robot's ground is 0.3 m
    (not a pit at 0 round it), and the band is counted from there."""
    elevation_map = make_map(backend, robot_ground_radius_m=0.3, min_height_m=-0.5, max_height_m=0.5)
    pose = Pose2D(0.0, 0.0, 0.0)
    cloud = np.array([[1.0, 0.0, 0.3], [1.2, 0.0, 0.75], [1.4, 0.0, -0.1], [1.6, 0.0, -0.3]], np.float32)
    stats = elevation_map.update(cloud, SENSOR, pose, 1.0, ground_z_m=0.3)
    assert (stats.fused, stats.dropped_height_band) == (3, 1)  # -0.3 m is 0.6 m below the robot
    row, col = elevation_map.world_to_cell(pose.x, pose.y)
    assert float(elevation_map.elevation[row, col]) == pytest.approx(0.3)
    assert_accounted(stats)
    rejected = elevation_map.update(cloud, SENSOR, pose, 2.0, ground_z_m=math.nan)
    assert rejected.rejected_pose == 1


def test_robot_ground_removes_the_rough_patch_a_standing_robot_maps_round_itself() -> None:
    """Standing still, the tilted MID-360 sees the floor near the robot only steeply, sparsely and
    noisily: the CNN reads rough ground all round the robot, and the local controller would not
    move off it. The robot's own footprint, known as ground, removes most of it."""
    config = M4Config()
    terrain = Terrain.flat(8.0, 8.0, 0.02).apply([FloorNoise(0.002, 0.3, 1)])
    estimator = TraversabilityEstimator(config.traversability, "cpu")
    medians = {}
    for radius_m in (0.0, 0.3):
        elevation_map = ElevationMap(
            dataclasses.replace(config.elevation_map, robot_ground_radius_m=radius_m), "cpu"
        )
        lidar = Mid360(config.sim, config.robot, seed=0)
        for k in range(30):
            frame = lidar.scan(terrain, Pose2D(0.0, 0.0, 0.0), stamp_s=0.1 * k)
            elevation_map.update(frame.points, frame.sensor_origin, frame.pose, frame.stamp_s)
        centre = elevation_map.cells // 2
        rows, cols = np.mgrid[0 : elevation_map.cells, 0 : elevation_map.cells]
        distance_m = np.hypot(rows - centre, cols - centre) * elevation_map.resolution_m
        traversability = estimator.infer(elevation_map.elevation, elevation_map.valid).numpy()
        medians[radius_m] = float(np.nanmedian(traversability[(distance_m >= 0.3) & (distance_m < 0.6)]))
    assert medians[0.0] < 0.8  # flat floor, read as doubtful
    assert medians[0.3] > 0.9


def test_height_band_and_minimum_distance_drop_points() -> None:
    elevation_map = make_map()
    cloud = np.array([[1.0, 0.0, 1.5], [1.0, 0.2, -1.5], [0.12, 0.0, 0.3], [1.0, 0.4, 0.1]], np.float32)
    stats = elevation_map.update(cloud, SENSOR, Pose2D(0, 0, 0), 0.0)
    assert (stats.dropped_height_band, stats.dropped_too_close, stats.fused) == (2, 1, 1)
    assert_accounted(stats)


def test_voxel_filter_merges_points_into_centroids() -> None:
    elevation_map = make_map(voxel_size_m=0.1)
    cloud = np.array([[1.01, 0.01, 0.0], [1.02, 0.02, 0.02], [1.5, 0.0, 0.0], [np.nan, 0, 0]], np.float32)
    stats = elevation_map.update(cloud, SENSOR, Pose2D(0, 0, 0), 0.0)
    assert (stats.dropped_voxel, stats.dropped_nonfinite, stats.fused) == (1, 1, 2)
    row, col = elevation_map.world_to_cell(1.015, 0.015)
    assert float(elevation_map.elevation[row, col]) == pytest.approx(0.01, abs=1e-6)
    assert_accounted(stats)


def test_default_has_no_voxel_filter_since_the_thesis_voxel_would_empty_the_map() -> None:
    rng = np.random.default_rng(9)
    cloud = synthetic_scan(rng, Pose2D(0, 0, 0))
    default = make_map()
    assert default.config.voxel_size_m == 0.0
    filled = default.update(cloud, SENSOR, Pose2D(0, 0, 0), 0.0).cells_updated
    thesis_voxel = make_map(voxel_size_m=0.5).update(cloud, SENSOR, Pose2D(0, 0, 0), 0.0).cells_updated
    assert filled > 0.5 * 125 * 125 and thesis_voxel < 0.02 * 125 * 125


EVERY_CELL_SCAN = """
import numpy as np
from m4bt.config import ElevationMapConfig
from m4bt.perception.elevation_map import ElevationMap
from m4bt.types import Pose2D

elevation_map = ElevationMap(ElevationMapConfig(length_m=0.8, resolution_m=0.04), device="cpu")
(x0, y0), n = elevation_map.grid_origin, elevation_map.cells
centres = (np.arange(n) + 0.5) * 0.04
xs, ys = np.meshgrid(x0 + centres, y0 + centres)
cells = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
bad = np.array([[np.nan, 0.0, 0.0], [np.inf, 0.0, 0.0], [1e30, -1e30, 0.0], [0.1, 0.0, 0.3]])
cloud = np.vstack([cells, cells, bad, cells + [0.0, 0.0, 0.5]]).astype(np.float32)
stats = elevation_map.update(cloud, (0.1, 0.0, 0.3), Pose2D(0.0, 0.0, 0.0), 1.0)
assert stats.cells_updated == n * n, stats
assert bool(elevation_map.valid.all()), "every cell known"
print(stats.fused, stats.outliers, stats.dropped_nonfinite, stats.dropped_out_of_map, stats.dropped_too_close)
"""


def test_the_fusion_kernel_stays_in_bounds_when_a_scan_touches_every_cell(tmp_path: Path) -> None:
    """Compiled with numba's bounds checks (in a process of its own, with its own cache), a scan
    with three points in every cell of a small map and bad points
    reads and writes only inside its arrays: the kernel writes a touched cell's slot before it
    knows whether the cell is new, so the list has one slot more than the map has cells."""
    env = {**os.environ, "NUMBA_BOUNDSCHECK": "1", "NUMBA_CACHE_DIR": str(tmp_path)}
    done = subprocess.run(
        [sys.executable, "-c", EVERY_CELL_SCAN], capture_output=True, text=True, timeout=300, env=env
    )
    assert done.returncode == 0, done.stderr[-2000:]
    fused, outliers, nonfinite, out_of_map, too_close = map(int, done.stdout.split())
    # no outliers: every point is gated against the prior, and every cell was unknown
    assert (fused, outliers, nonfinite, out_of_map, too_close) == (1200, 0, 2, 1, 1)


# ---------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("backend", BACKENDS)
def test_empty_cloud_is_accepted_and_changes_nothing(backend: str) -> None:
    elevation_map = make_map(backend)
    stats = elevation_map.update(np.empty((0, 3), np.float32), SENSOR, Pose2D(0, 0, 0), 0.0)
    assert stats == ScanStats(scans=1)
    assert not elevation_map.valid.any() and elevation_map.last_stamp_s == 0.0


@pytest.mark.parametrize("backend", BACKENDS)
def test_all_nan_cloud_is_dropped_and_counted(backend: str) -> None:
    elevation_map = make_map(backend)
    stats = elevation_map.update(np.full((500, 3), np.nan, np.float32), SENSOR, Pose2D(0, 0, 0), 0.0)
    assert (stats.dropped_nonfinite, stats.fused, stats.cells_updated) == (500, 0, 0)
    assert not elevation_map.valid.any()
    assert_map_valid(elevation_map)


@pytest.mark.parametrize("backend", BACKENDS)
def test_inf_values_are_dropped_and_the_rest_fused(backend: str) -> None:
    rng = np.random.default_rng(2)
    elevation_map = make_map(backend)
    cloud = synthetic_scan(rng, Pose2D(0, 0, 0), points=1_000, half_width_m=2.0)
    cloud[:10, 0] = np.inf
    cloud[10:20, 2] = -np.inf
    cloud[20:25, 1] = np.nan
    cloud[25:30] = [1e30, 1e30, 0.0]  # finite but far outside the map
    stats = elevation_map.update(cloud, SENSOR, Pose2D(0, 0, 0), 0.0)
    assert stats.dropped_nonfinite == 25 and stats.dropped_out_of_map == 5
    assert stats.fused == 970
    assert_accounted(stats)
    assert_map_valid(elevation_map)


def test_two_million_point_cloud_is_subsampled_and_counted() -> None:
    rng = np.random.default_rng(4)
    elevation_map = make_map()
    cloud = synthetic_scan(rng, Pose2D(0, 0, 0), points=2_000_000, half_width_m=2.4)
    stats = elevation_map.update(cloud, SENSOR, Pose2D(0, 0, 0), 0.0)
    cap = elevation_map.config.max_points_per_scan
    assert stats.received == 2_000_000
    assert stats.received - stats.subsampled <= cap
    assert stats.subsampled == 2_000_000 - len(cloud[:: math.ceil(2_000_000 / cap)])
    assert stats.fused > 0.9 * cap
    assert_accounted(stats)
    assert_map_valid(elevation_map)


@pytest.mark.parametrize("bad", [Pose2D(math.nan, 0, 0), Pose2D(0, math.inf, 0), Pose2D(0, 0, math.nan)])
def test_pose_with_nan_rejects_the_scan(bad: Pose2D) -> None:
    rng = np.random.default_rng(1)
    elevation_map = make_map()
    elevation_map.update(synthetic_scan(rng, Pose2D(0, 0, 0), points=500), SENSOR, Pose2D(0, 0, 0), 0.0)
    before = elevation_map.snapshot()
    stats = elevation_map.update(synthetic_scan(rng, Pose2D(0, 0, 0), points=500), SENSOR, bad, 0.1)
    assert (stats.rejected_pose, stats.dropped_rejected_scan, stats.fused) == (1, 500, 0)
    np.testing.assert_array_equal(elevation_map.elevation.numpy(), before.elevation_m)
    assert elevation_map.grid_origin == (before.origin_x_m, before.origin_y_m)
    assert elevation_map.last_stamp_s == 0.0  # a rejected scan does not advance time
    nan_origin = elevation_map.update(
        np.zeros((3, 3), np.float32), (0.0, math.nan, 0.3), Pose2D(0, 0, 0), 0.2
    )
    assert nan_origin.rejected_pose == 1
    assert elevation_map.totals.rejected_pose == 2
    assert_map_valid(elevation_map)


def test_stamps_that_go_backwards_are_dropped_and_counted() -> None:
    rng = np.random.default_rng(6)
    elevation_map = make_map()
    cloud = synthetic_scan(rng, Pose2D(0, 0, 0), points=300)
    assert elevation_map.update(cloud, SENSOR, Pose2D(0, 0, 0), 5.0).fused > 0
    known_before = int(elevation_map.valid.sum())
    for stamp_s in (4.9, 5.0, math.nan, -math.inf):
        stats = elevation_map.update(cloud + 0.5, SENSOR, Pose2D(0, 0, 0), stamp_s)
        assert (stats.rejected_stamp, stats.dropped_rejected_scan) == (1, 300)
        assert_accounted(stats)
    assert int(elevation_map.valid.sum()) == known_before
    assert elevation_map.totals.rejected_stamp == 4 and elevation_map.last_stamp_s == 5.0
    assert elevation_map.update(cloud, SENSOR, Pose2D(0, 0, 0), 5.1).rejected_stamp == 0


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_fifty_metre_jump_recentres_and_clears_the_map(backend: str) -> None:
    rng = np.random.default_rng(8)
    elevation_map = make_map(backend)
    elevation_map.update(synthetic_scan(rng, Pose2D(0, 0, 0)), SENSOR, Pose2D(0, 0, 0), 0.0)
    assert elevation_map.valid.any()
    far = Pose2D(50.0, -50.0, 1.0)
    stats = elevation_map.update(np.empty((0, 3), np.float32), SENSOR, far, 0.1)
    assert stats.recentred == 1
    assert not elevation_map.valid.any() and torch.isnan(elevation_map.last_update_s).all()
    assert elevation_map.center_xy == pytest.approx(
        elevation_map.cell_to_world(*elevation_map.world_to_cell(50.0, -50.0)), abs=1e-9
    )
    stats = elevation_map.update(synthetic_scan(rng, far, box_terrain), SENSOR, far, 0.2)
    assert stats.fused > 0 and int(elevation_map.valid.sum()) == stats.cells_updated
    assert_map_valid(elevation_map)


def test_wrong_shape_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        make_map().update(np.zeros((10, 4), np.float32), SENSOR, Pose2D(0, 0, 0), 0.0)


def test_snapshot_is_an_independent_copy() -> None:
    elevation_map = make_map()
    elevation_map.update(single_point_cloud(1.02, 0.0, 0.1), SENSOR, Pose2D(0, 0, 0), 0.0)
    snapshot = elevation_map.snapshot()
    row, col = elevation_map.world_to_cell(1.02, 0.0)
    elevation_map.update(single_point_cloud(0.5, 0.0, 0.2), SENSOR, Pose2D(1.0, 0, 0), 0.1)
    assert snapshot.valid.sum() == 1 and snapshot.elevation_m[row, col] == pytest.approx(0.1)
    assert (snapshot.stamp_s, snapshot.resolution_m) == (0.0, 0.04)
    assert elevation_map.grid_origin != (snapshot.origin_x_m, snapshot.origin_y_m)
    assert not bool(elevation_map.valid[row, col])  # the map moved on; the snapshot did not


def test_auto_backend_is_the_compiled_kernel_on_cpu() -> None:
    assert ElevationMap(ElevationMapConfig(), device="cpu").fusion_backend == "numba"
    assert make_map("torch").fusion_backend == "torch"
    with pytest.raises(ValueError, match="only on CPU"):
        ElevationMap(ElevationMapConfig(fusion_backend="numba"), device="meta")


def test_clearing_forgets_the_cells_and_marks_them_changed() -> None:
    elevation_map = make_map()
    points = np.array([[0.5, 0.0, 0.05], [2.0, 0.0, 0.1]], dtype=np.float32)
    elevation_map.update(points, SENSOR, Pose2D(0.0, 0.0, 0.0), 1.0)
    elevation_map.take_changed()
    cleared = elevation_map.clear_within(0.5, 0.0, 0.3)
    layers = elevation_map.snapshot()
    row, col = elevation_map.world_to_cell(0.5, 0.0)
    far_row, far_col = elevation_map.world_to_cell(2.0, 0.0)
    assert cleared > 0 and not layers.valid[row, col] and layers.valid[far_row, far_col]
    changed = elevation_map.take_changed()
    assert changed[row, col] and not changed[far_row, far_col]
    elevation_map.update(points, SENSOR, Pose2D(0.0, 0.0, 0.0), 2.0)  # observed afresh
    assert elevation_map.snapshot().valid[row, col]
