"""Polygonal geofences and keep-out zones: the geometry, the fenced plans, and bad settings.

The mission end to end (``missions/keepout_zone.yaml``) is in ``tests/sim/test_missions.py``.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from m4bt.config import M4Config, apply_overrides
from m4bt.executive.mission import validate_mission
from m4bt.planning.controller import LocalController
from m4bt.planning.geofence import (
    MAX_POLYGON_VERTICES,
    MissionArea,
    edge_distance_m,
    inside_polygon,
    mission_area,
    polygon_problem,
)
from m4bt.planning.service import PlanningService
from m4bt.planning.shape import Footprint
from m4bt.types import ControlStatus, CostGrid, Pose2D, ReasonCode
from tests.planning.test_controller import drive, open_floor

ROOT = Path(__file__).parents[2]
L_SHAPE = ((0.0, 0.0), (4.0, 0.0), (4.0, 1.0), (1.0, 1.0), (1.0, 4.0), (0.0, 4.0))
"""An L of 1 m wide arms along x and y: concave, so its bounding box is not the area."""
HALF_WIDTH_M = M4Config().robot.width_m / 2.0


def points(*xy: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """A 1 x N grid of points, as the geofence functions take them."""
    array = np.asarray(xy, dtype=np.float64)
    return array[:, 0][None, :], np.zeros((1, 1)) + array[:, 1][None, :]


@pytest.mark.parametrize("polygon", [L_SHAPE, L_SHAPE[::-1]])
def test_points_inside_a_concave_polygon_in_either_turn(polygon: tuple[tuple[float, float], ...]) -> None:
    xs = np.array([[0.5, 3.5, 0.5, 2.5, 3.5, -0.1, 0.5]])
    ys = np.array([[0.5], [0.5], [3.5], [2.5], [3.0], [0.5], [4.1]])
    inside = inside_polygon(polygon, xs, ys)
    # rows are the ys, columns the xs: the diagonal pairs them
    assert np.diagonal(inside).tolist() == [True, True, True, False, False, False, False]


def test_the_distance_to_a_polygons_edges() -> None:
    square = ((0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0))
    xs = np.array([[1.0, 1.0, 3.0, -1.0]])
    ys = np.array([[1.0], [0.25], [3.0], [1.0]])
    distance = np.diagonal(edge_distance_m(square, xs, ys))
    assert distance == pytest.approx([1.0, 0.25, np.sqrt(2.0), 1.0])


@pytest.mark.parametrize(
    ("polygon", "problem"),
    [
        (((0.0, 0.0), (1.0, 0.0)), "at least 3 vertices, found 2"),
        (((0.0, 0.0), (1.0, 1.0), (2.0, 2.0)), "no area"),
        (((0.0, 0.0), (2.0, 2.0), (2.0, 0.0), (0.0, 2.0)), "edges 1 and 3 cross"),
        (((0.0, 0.0), (4.0, 0.0), (4.0, 2.0), (2.0, 0.0), (0.0, 2.0)), "cross"),
        (tuple((np.cos(a), np.sin(a)) for a in np.linspace(0, 6.28, MAX_POLYGON_VERTICES + 1)), "at most"),
    ],
)
def test_a_polygon_that_cannot_fence_is_named(polygon: tuple[tuple[float, float], ...], problem: str) -> None:
    found = polygon_problem(polygon)
    assert found is not None and problem in found


def test_a_simple_polygon_has_no_problem() -> None:
    assert polygon_problem(L_SHAPE) is None
    assert polygon_problem(((0.0, 0.0), (1.0, 0.0), (0.0, 1.0))) is None


def open_grid() -> CostGrid:
    """6 m x 6 m of known free floor at 0.1 m, origin (-1, -1)."""
    return CostGrid(np.zeros((60, 60), dtype=np.int8), 0.1, -1.0, -1.0)


def test_plans_stay_inside_a_polygonal_geofence_with_the_body_clear_of_its_edge() -> None:
    config = apply_overrides(M4Config(), {"planner": {"geofence_polygon_m": [list(p) for p in L_SHAPE]}})
    start, goal = (3.5, 0.5), (0.5, 3.5)
    fenced = PlanningService(config).plan(open_grid(), start, goal)
    assert fenced.found
    xs, ys = fenced.waypoints[:, 0][None, :], fenced.waypoints[:, 1][:, None]
    assert np.diagonal(inside_polygon(L_SHAPE, xs, ys)).all()
    inner = fenced.waypoints[1:-1]  # the start and the goal are the caller's
    clear = np.diagonal(edge_distance_m(L_SHAPE, inner[:, 0][None, :], inner[:, 1][:, None]))
    assert clear.min() >= HALF_WIDTH_M - 0.05  # cell centres: within half a cell of the margin
    free = PlanningService(M4Config()).plan(open_grid(), start, goal)
    assert free.length_m < 4.5 < fenced.length_m  # unfenced, the path cuts across the L's corner


def test_plans_keep_out_of_a_keepout_zone() -> None:
    zone = ((1.5, 0.6), (2.5, 0.6), (2.5, 3.4), (1.5, 3.4))
    config = apply_overrides(M4Config(), {"planner": {"keepout_zones_m": [[list(p) for p in zone]]}})
    plan = PlanningService(config).plan(open_grid(), (0.5, 2.0), (3.5, 2.0))
    assert plan.found
    # sample the path densely: no point of it may enter the zone or come within the margin
    steps = [np.linspace(a, b, 20) for a, b in zip(plan.waypoints[:-1], plan.waypoints[1:], strict=True)]
    line = np.vstack(steps)
    near = np.diagonal(edge_distance_m(zone, line[:, 0][None, :], line[:, 1][:, None]))
    inside = np.diagonal(inside_polygon(zone, line[:, 0][None, :], line[:, 1][:, None]))
    assert not inside.any() and near.min() >= HALF_WIDTH_M - 0.08
    assert plan.length_m > 3.5  # round the zone, not through it


def test_a_goal_in_a_keepout_zone_finds_no_path() -> None:
    zone = [[1.0, 1.0], [3.0, 1.0], [3.0, 3.0], [1.0, 3.0]]
    config = apply_overrides(M4Config(), {"planner": {"keepout_zones_m": [zone]}})
    assert not PlanningService(config).plan(open_grid(), (0.0, 0.0), (2.0, 2.0)).found
    area = mission_area(config)
    assert area is not None and area.why_fenced(2.0, 2.0) is not None and area.why_fenced(0.0, 0.0) is None


FENCED_AREAS = (
    MissionArea(
        polygon_m=L_SHAPE,
        keepouts_m=(((0.2, 0.2), (0.8, 0.2), (0.8, 0.6)), ((2.5, 2.5), (6.0, 2.5), (6.0, 6.0), (2.5, 6.0))),
        margin_m=HALF_WIDTH_M,
    ),
    MissionArea(keepouts_m=(((0.0, 0.0), (5.5, 0.0), (5.5, 5.5), (0.0, 5.5)),), margin_m=HALF_WIDTH_M),
)
"""An L fence with two zones, and one large zone that holds blocks far from all of its edges."""


@pytest.mark.parametrize("area", FENCED_AREAS)
@pytest.mark.parametrize("corner", [(0, 0), (5, 5), (12, 3), (25, 25), (30, 30), (33, 2), (50, 44)])
def test_a_block_of_the_lattice_is_fenced_as_the_whole_grid_is(
    area: MissionArea, corner: tuple[int, int]
) -> None:
    """The controller's window (``fenced_block``) against the planner's whole mask: the same cells,
    beside an edge, far from every edge, inside a large zone and reaching beyond the grid (only the
    edges near a block are measured)."""
    grid = CostGrid(np.zeros((60, 60), dtype=np.int8), 0.1, -0.5, -0.5)
    whole = area.fenced_cells(grid)
    row0, col0 = corner
    block = area.fenced_block(grid, row0, col0, (12, 14))
    inside = whole[row0 : row0 + 12, col0 : col0 + 14]
    assert np.array_equal(block[: inside.shape[0], : inside.shape[1]], inside)


SQUARE_ZONE = ((1.0, -0.6), (2.0, -0.6), (2.0, 0.6), (1.0, 0.6))
"""A 1 m x 1.2 m keep-out zone across the x axis, on the controller tests' open floor."""


def body_outline(trajectory: np.ndarray, footprint: Footprint) -> np.ndarray:
    """(M, 2) points every ~2.5 cm on the outline of the robot's (unpadded) rectangle at each pose
    (N, 3) of x, y, yaw."""
    u = np.linspace(-1.0, 1.0, 21)
    half_length, half_width = footprint.length_m / 2.0, footprint.width_m / 2.0
    local = np.concatenate(
        [
            np.stack([u * half_length, np.full_like(u, half_width)], axis=1),
            np.stack([u * half_length, np.full_like(u, -half_width)], axis=1),
            np.stack([np.full_like(u, half_length), u * half_width], axis=1),
            np.stack([np.full_like(u, -half_length), u * half_width], axis=1),
        ]
    )
    x, y, yaw = (trajectory[:, k][:, None] for k in range(3))
    along, across = local[:, 0][None, :], local[:, 1][None, :]
    world_x = x + np.cos(yaw) * along - np.sin(yaw) * across
    world_y = y + np.sin(yaw) * along + np.cos(yaw) * across
    return np.stack([world_x.ravel(), world_y.ravel()], axis=1)


def depth_in_zone_m(zone: tuple[tuple[float, float], ...], points_xy: np.ndarray) -> float:
    """How far (m) the deepest of the points lies inside ``zone``; 0 when none does."""
    xs, ys = points_xy[:, 0][None, :], points_xy[:, 1][None, :]
    inside = inside_polygon(zone, xs, ys)[0]
    return float(edge_distance_m(zone, xs, ys)[0][inside].max()) if inside.any() else 0.0


def test_the_controller_keeps_the_body_out_of_a_keepout_zone() -> None:
    """A path straight through a zone (a planner that did not know it): the controller with the
    mission area stops the body short of the zone; without it, it drives through."""
    config = M4Config()
    area = MissionArea(keepouts_m=(SQUARE_ZONE,), margin_m=HALF_WIDTH_M)
    path = np.stack([np.linspace(0.0, 3.0, 31), np.zeros(31)], axis=1)
    footprint = Footprint.from_config(config)
    fenced = LocalController.from_config(config, area)
    output, _, trajectory = drive(fenced, open_floor(), path, Pose2D(0.0, 0.0, 0.0))
    assert output.status is ControlStatus.ABORTED and output.reason is ReasonCode.CONTROLLER_ABORTED
    assert trajectory[:, 0].max() > 0.3  # it drove up to the zone
    assert depth_in_zone_m(SQUARE_ZONE, body_outline(trajectory, footprint)) == 0.0
    free = LocalController.from_config(config)
    output, _, trajectory = drive(free, open_floor(), path, Pose2D(0.0, 0.0, 0.0))
    assert output.status is ControlStatus.SUCCEEDED
    assert depth_in_zone_m(SQUARE_ZONE, body_outline(trajectory, footprint)) > 0.4  # through its middle


def test_a_turn_on_the_spot_beside_a_keepout_zone_is_not_safe() -> None:
    """0.33 m from the zone's edge the body's side is clear (0.265 m, padded 0.285 m) but its
    corners (0.371 m from the centre) would sweep into the zone: the recovery moves' check refuses
    the turn with the mission area, and still allows driving along the edge."""
    config = M4Config()
    area = MissionArea(keepouts_m=(SQUARE_ZONE,), margin_m=HALF_WIDTH_M)
    beside = Pose2D(1.5, 0.6 + 0.33, 0.0)
    fenced, free = LocalController.from_config(config, area), LocalController.from_config(config)
    grid = CostGrid(np.zeros((250, 250), dtype=np.int8), 0.04, -5.0, -5.0)  # the sim's detail cells
    assert free.motion_is_safe(beside, grid, 0.0, math.pi)
    assert not fenced.motion_is_safe(beside, grid, 0.0, math.pi)
    assert fenced.motion_is_safe(beside, grid, 0.4, 0.0)


def test_the_fence_mask_follows_the_grid() -> None:
    """The service keeps the mask while the grid's geometry stays, and makes it again when the
    grid moves (a rolling costmap)."""
    zone = [[1.0, 1.0], [3.0, 1.0], [3.0, 3.0], [1.0, 3.0]]
    planner = PlanningService(apply_overrides(M4Config(), {"planner": {"keepout_zones_m": [zone]}}))
    assert not planner.plan(open_grid(), (0.0, 0.0), (2.0, 2.0)).found
    moved = CostGrid(np.zeros((60, 60), dtype=np.int8), 0.1, 1.5, 1.5)  # the zone's corner (3, 3) is in it
    assert not planner.plan(moved, (4.0, 4.0), (2.5, 2.5)).found
    assert planner.plan(moved, (4.0, 4.0), (4.0, 6.0)).found
    corners = tuple((x, y) for x, y in zone)
    assert MissionArea(keepouts_m=(corners,)).fenced_cells(moved)[:10, :10].all()


MISSION = """\
tree: {tree}
goals:
  - [1.0, 0.5]
  - [2.0, 2.0]
backend: ros
config:
  planner:
    geofence_polygon_m: {polygon}
    keepout_zones_m:
      - [[1.5, 1.5], [2.5, 1.5], [2.5, 2.5], [1.5, 2.5]]
      - {zone}
"""
GOOD_POLYGON = "[[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]]"
GOOD_ZONE = "[[3.0, 0.0], [4.0, 0.0], [4.0, 1.0]]"


def write_mission(tmp_path: Path, polygon: str = GOOD_POLYGON, zone: str = GOOD_ZONE) -> Path:
    mission = tmp_path / "fenced.yaml"
    mission.write_text(MISSION.format(tree=ROOT / "trees" / "default.yaml", polygon=polygon, zone=zone))
    return mission


def test_a_goal_in_a_keepout_zone_is_reported_at_its_line(tmp_path: Path) -> None:
    mission = write_mission(tmp_path)
    (error,) = validate_mission(mission)
    assert str(error).startswith(
        f"{mission}:4:5: goal 2 cannot be planned to: it lies in planner.keepout_zones_m[0]"
    )


def test_a_crossing_geofence_polygon_is_reported_at_its_line(tmp_path: Path) -> None:
    mission = write_mission(tmp_path, polygon="[[0.0, 0.0], [4.0, 4.0], [4.0, 0.0], [0.0, 4.0]]")
    (error,) = validate_mission(mission)
    assert str(error).startswith(f"{mission}:8:25: config: 'planner.geofence_polygon_m': edges 1 and 3 cross")


def test_a_keepout_zone_of_two_vertices_is_reported_at_its_own_line(tmp_path: Path) -> None:
    mission = write_mission(tmp_path, zone="[[3.0, 0.0], [4.0, 0.0]]")
    (error,) = validate_mission(mission)
    assert str(error).startswith(
        f"{mission}:11:9: config: 'planner.keepout_zones_m[1]': a polygon needs at least 3"
    )


@pytest.mark.parametrize(
    ("polygon", "message"),
    [
        ("[[0.0, 0.0], [.nan, 0.0], [4.0, 4.0]]", "planner.geofence_polygon_m"),
        ("[[0.0, 0.0, 1.0], [4.0, 0.0], [4.0, 4.0]]", "expected 2 values"),
        ("[0.0, 0.0, 4.0, 4.0]", "geofence_polygon_m[0]"),
    ],
)
def test_m4bt_validate_refuses_a_malformed_polygon_with_exit_2_and_no_traceback(
    tmp_path: Path, polygon: str, message: str
) -> None:
    mission = write_mission(tmp_path, polygon=polygon)
    done = subprocess.run(
        [sys.executable, "-m", "m4bt", "validate", str(mission)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 2
    assert "Traceback" not in done.stderr + done.stdout
    assert f"{mission}:8:" in done.stderr and message in done.stderr
