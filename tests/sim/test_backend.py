"""The sim backend's parts: map mosaic, costmap cut, terrain cost, plan records, the stack's rules, goals."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from m4bt.config import M4Config
from m4bt.executive.mission import load_mission
from m4bt.report import Timeline, TimelinePhase
from m4bt.sim.backend import MapMosaic, create_backend, driven_terrain_cost, world_costmap
from m4bt.tree import TreeLoadError
from m4bt.types import CostGrid, Mode

ROOT = Path(__file__).parents[2]

CORRIDOR = """\
tree: {tree}
world:
  size_m: [6.0, 3.0]
  start: {{x: 1.0, y: 1.5}}
  features:
    - {{type: wall, x0: 0.05, y0: 0.05, x1: 5.95, y1: 0.05}}
goals:
{goals}
config:
  executive: {{tick_rate_hz: 20.0}}
time_limit_s: {limit}
backend: sim
"""


def corridor_mission(tmp_path: Path, goals: str = "  - [4.5, 1.5]", limit: float = 60.0) -> Path:
    path = tmp_path / "corridor.yaml"
    path.write_text(CORRIDOR.format(tree=ROOT / "trees" / "default.yaml", goals=goals, limit=limit))
    return path


def test_mosaic_places_snapshots_by_world_cell() -> None:
    mosaic = MapMosaic((0.0, 1.0, 0.0, 0.4), 0.04)
    assert mosaic.elevation.shape == (10, 25)
    patch = np.full((4, 4), 0.3, dtype=np.float32)
    patch[0, 0] = np.nan
    mosaic.add(patch, patch * 2, origin_x_m=-0.08, origin_y_m=0.2)
    known = np.argwhere(np.isfinite(mosaic.elevation))
    assert known.min(axis=0).tolist() == [5, 0] and known.max(axis=0).tolist() == [8, 1]
    assert np.nanmax(mosaic.traversability) == pytest.approx(0.6)
    mosaic.add(np.zeros((2, 2), np.float32), np.zeros((2, 2), np.float32), origin_x_m=5.0, origin_y_m=5.0)
    assert np.isfinite(mosaic.elevation).sum() == len(known)  # outside the world: nothing written
    layer = mosaic.layer(mosaic.elevation)
    assert layer.extent_m == pytest.approx((0.0, 1.0, 0.0, 0.4))


def test_world_costmap_cuts_the_world_and_marks_unknown() -> None:
    data = np.full((100, 100), -1, dtype=np.int8)
    data[50:60, 50:70] = 30
    grid = CostGrid(data, 0.1, -5.0, -5.0)
    layer = world_costmap(grid, (0.0, 2.0, 0.0, 1.0))
    assert layer.values.shape == (10, 20) and np.all(layer.values == 30)
    assert (layer.origin_x_m, layer.origin_y_m) == pytest.approx((0.0, 0.0))
    outside = world_costmap(grid, (1.5, 3.0, 0.0, 1.0))
    assert np.isnan(outside.values[:, 5:]).all() and (outside.values[:, :5] == 30).all()


def test_driven_terrain_cost_counts_ground_stretches_only() -> None:
    data = np.zeros((10, 40), dtype=np.int8)
    data[:, 10:20] = 50  # 1 m of cost 50 between x = 1 and 2
    grid = CostGrid(data, 0.1, 0.0, 0.0)
    x = np.linspace(0.05, 3.95, 40)
    n = len(x)

    def line(phase: np.ndarray) -> Timeline:
        return Timeline(
            x, x, np.full(n, 0.5), np.zeros(n), np.zeros(n), phase.astype(np.int8), np.zeros((n, 3))
        )

    config = M4Config()
    driven = driven_terrain_cost(line(np.zeros(n)), grid, config)
    assert driven == pytest.approx(0.5 * 1.0 / 0.1, rel=1e-6)  # integral of T ds / 0.1 m
    flying = np.where((x > 0.8) & (x < 2.2), TimelinePhase.FLYING, TimelinePhase.GROUND)
    assert driven_terrain_cost(line(flying), grid, config) == pytest.approx(0.0, abs=1e-9)
    data[:, 25:30] = 100  # 0.5 m of impassable ground, which the planner's table would block
    assert driven_terrain_cost(line(np.zeros(n)), grid, config) == pytest.approx(
        5.0 + 1.0 * 0.5 / 0.1, rel=1e-6
    )


def test_the_costmap_clears_the_robots_footprint(tmp_path: Path) -> None:
    backend = create_backend(load_mission(corridor_mission(tmp_path)))
    pipeline = backend.perception.pipeline
    pose = backend.robot.pose()
    row, col = pipeline.costmap().world_to_cell(pose.x, pose.y)
    with pipeline.world_costmap._lock:
        pipeline.world_costmap._data[row - 5 : row + 6, col - 5 : col + 6] = 90
        pipeline.world_costmap._version += 1
    seen = backend.perception.costmap()
    assert seen.data[row, col] == 0 and seen.data[row + 2, col] == 0  # within the 0.235 m radius
    assert seen.data[row + 4, col] == 90 and seen.data[row, col - 4] == 90  # outside it
    assert backend.perception.costmap() is seen  # cached while neither grid nor cell changes
    assert pipeline.costmap().data[row, col] == 90  # the perception's own map is untouched


def test_the_backend_records_every_plan_at_its_clock_time(tmp_path: Path) -> None:
    backend = create_backend(load_mission(corridor_mission(tmp_path)))
    backend.wait_until(2.5)
    grid = CostGrid(np.zeros((40, 70), dtype=np.int8), 0.1, 0.0, 0.0)
    found = backend.planner.plan(grid, (1.0, 1.5), (4.5, 1.5))
    (record,) = backend.plans.records
    assert found.found and record.stamp_s == pytest.approx(2.5)
    assert record.waypoints[-1].tolist() == [4.5, 1.5] and record.reason == found.reason
    outside = backend.planner.plan(grid, (1.0, 1.5), (6.5, 1.5))  # beyond the world's 6 m edge
    assert not outside.found and backend.plans.records[-1].reason == outside.reason


def test_scans_taken_off_the_ground_are_dropped_and_counted(tmp_path: Path) -> None:
    backend = create_backend(load_mission(corridor_mission(tmp_path)))
    frame = None
    while frame is None:
        backend.wait_until(backend.clock.now() + 0.05)
        frame = backend.robot.point_cloud()
    backend.services.perception.update(frame)
    assert backend.perception.fused_stamps_s == [frame.stamp_s]
    transformed = backend.robot.transform(Mode.AERIAL)
    while not transformed.done():
        backend.wait_until(backend.clock.now() + 0.1)
    assert transformed.result() and backend.robot.mode() is Mode.AERIAL
    backend.services.perception.update(frame)
    assert backend.pipeline.scans_off_ground == 1 and len(backend.perception.fused_stamps_s) == 1
    assert backend.pipeline.totals.scans == 1  # the second scan never reached the map


def test_a_goal_outside_the_world_is_a_mission_error_with_its_line(tmp_path: Path) -> None:
    path = corridor_mission(tmp_path, goals="  - [4.5, 1.5]\n  - [9.0, 1.5]")
    with pytest.raises(TreeLoadError) as raised:
        create_backend(load_mission(path))
    (error,) = raised.value.errors
    assert str(error).startswith(f"{path}:9:5: goal 2 (9, 1.5) lies outside the world")
    assert "x in [0, 6)" in str(error)


def test_a_goal_on_an_obstacle_is_a_mission_error(tmp_path: Path) -> None:
    path = corridor_mission(tmp_path, goals="  - [3.0, 0.1]")
    with pytest.raises(TreeLoadError, match=r"goal 1 \(3, 0.1\) is not free ground.*nearest free point"):
        create_backend(load_mission(path))


THREADS_AFTER_SCANS = """\
import sys
import torch
from m4bt.executive.mission import load_mission
from m4bt.sim.backend import create_backend

backend = create_backend(load_mission(sys.argv[1]))
torch.nn.functional.conv2d(torch.ones(1, 2, 64, 64), torch.ones(4, 2, 3, 3))  # torch's pool starts
fused = 0
while fused < 3:
    backend.wait_until(backend.clock.now() + 0.05)
    frame = backend.robot.point_cloud()
    if frame is not None:
        backend.services.perception.update(frame)
        fused += 1
print(torch.get_num_threads(), backend.estimator.runtime)
"""


def test_the_simulators_lidar_does_not_change_the_threads_perception_runs_on(tmp_path: Path) -> None:
    # numba's OpenMP layer sets OpenMP's thread count (torch's) to every CPU on its first
    # parallel launch, the LiDAR's first scan; a fresh process shows that first launch.
    mission = (
        corridor_mission(tmp_path)
        .read_text()
        .replace(
            "executive: {tick_rate_hz: 20.0}",
            "executive: {tick_rate_hz: 20.0}\n  perception: {torch_threads: 1, traversability_period_s: 0.0}",
        )
    )
    path = tmp_path / "one_thread.yaml"
    path.write_text(mission)
    script = tmp_path / "threads.py"
    script.write_text(THREADS_AFTER_SCANS)
    done = subprocess.run(
        [sys.executable, str(script), str(path)], capture_output=True, text=True, timeout=300, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["1", "onnxruntime"]
