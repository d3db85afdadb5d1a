"""The planning service of every backend: the geofence, path keeping, and the goal as the path's end."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from m4bt.config import ConfigError, M4Config, apply_overrides
from m4bt.executive.mission import validate_mission
from m4bt.planning.geofence import MissionArea, fenced, mission_area
from m4bt.planning.service import PlanAttempt, PlanningService
from m4bt.types import CostGrid


def walled_grid() -> CostGrid:
    """Unknown everywhere (optimistic), with a wall across x 0.5 .. 1.5 m, y 0 .. 2 m."""
    data = np.full((60, 60), -1, dtype=np.int8)
    data[20:40, 20:30] = 100
    return CostGrid(data, 0.1, -1.5, -2.0)


def test_paths_end_at_the_goal_and_a_valid_path_is_kept() -> None:
    planner = PlanningService(M4Config())
    attempts: list[PlanAttempt] = []
    planner.add_listener(attempts.append)
    grid = CostGrid(np.zeros((40, 40), dtype=np.int8), 0.1, 0.0, 0.0)
    first = planner.plan(grid, (0.5, 0.5), (3.47, 3.52))
    second = planner.plan(grid, (0.6, 0.6), (3.47, 3.52))
    assert first.found and second.found
    assert second.waypoints[-1].tolist() == [3.47, 3.52]  # the goal, not its cell's centre
    assert attempts[1].fresh.waypoints[-1].tolist() == pytest.approx([3.45, 3.55])
    steps_m = np.linalg.norm(np.diff(second.waypoints, axis=0), axis=1)
    assert second.length_m == pytest.approx(float(steps_m.sum()))
    blocked = grid.data.copy()
    blocked[:, 20] = 100
    failed = planner.plan(CostGrid(blocked, 0.1, 0.0, 0.0), (0.6, 0.6), (3.5, 3.5))
    assert not failed.found and attempts[-1].chosen.reason == failed.reason and len(attempts) == 3


def test_the_world_fences_plans_in() -> None:
    grid = walled_grid()
    fenced_grid = fenced(grid, MissionArea((0.0, 4.0, 0.0, 2.0)).fenced_cells(grid), 100)
    assert fenced_grid.data[0, 0] == 100 and fenced_grid.data[45, 25] == 100
    assert fenced_grid.data[25, 35] == -1
    inside = PlanningService(M4Config(), area_m=(0.0, 4.0, 0.0, 2.0)).plan(grid, (0.2, 1.0), (3.0, 1.0))
    assert not inside.found  # without the fence the path would run round the wall outside the world
    assert PlanningService(M4Config()).plan(grid, (0.2, 1.0), (3.0, 1.0)).found


def test_a_missions_geofence_fences_plans_on_any_backend() -> None:
    config = apply_overrides(M4Config(), {"planner": {"geofence_m": [0.0, 4.0, 0.0, 2.0]}})
    planner = PlanningService(config)
    assert planner.area is not None and planner.area.box_m == (0.0, 4.0, 0.0, 2.0)
    assert not planner.plan(walled_grid(), (0.2, 1.0), (3.0, 1.0)).found
    narrowed = mission_area(config, (-1.0, 3.0, 0.5, 9.0))
    assert narrowed is not None and narrowed.box_m == (0.0, 3.0, 0.5, 2.0)  # narrowed to the world
    world = mission_area(M4Config(), (-1.0, 3.0, 0.5, 9.0))
    assert world is not None and world.box_m == (-1.0, 3.0, 0.5, 9.0)
    assert mission_area(M4Config()) is None


@pytest.mark.parametrize("fence", [(0.0, 4.0, 0.0), (4.0, 0.0, 0.0, 2.0), (0.0, 4.0, 2.0, 2.0)])
def test_a_malformed_geofence_is_a_config_error(fence: tuple[float, ...]) -> None:
    config = M4Config()
    config = dataclasses.replace(config, planner=dataclasses.replace(config.planner, geofence_m=fence))
    with pytest.raises(ConfigError, match=r"planner\.geofence_m"):
        PlanningService(config)


def test_m4bt_validate_reports_a_malformed_geofence_at_its_line(tmp_path: Path) -> None:
    tree = Path(__file__).parents[2] / "trees" / "default.yaml"
    mission = tmp_path / "fenced.yaml"
    mission.write_text(
        f"tree: {tree}\ngoals: [[1.0, 0.0]]\nbackend: ros\n"
        "config:\n  planner:\n    geofence_m: [4.0, 0.0, 0.0, 2.0]\n"
    )
    (error,) = validate_mission(mission)
    assert str(error).startswith(f"{mission}:6:17: config: 'planner.geofence_m'")
