"""Incremental replanning (D* Lite): exactly the Dijkstra cost while the map changes and the robot moves."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from benchmarks.planning import dijkstra_reference
from m4bt.clock import ManualClock
from m4bt.config import EnergyConfig, PlannerConfig
from m4bt.planning.astar import GroundPlanner
from m4bt.types import CostGrid, ReasonCode

RES = 0.1
UNPRUNED = dataclasses.replace(PlannerConfig(), prune_path=False)


def test_replans_equal_dijkstra_while_the_map_changes_and_the_robot_moves() -> None:
    """40 random maps, 8 plans each to one goal: after each plan the robot moves two cells along
    the path and a random 4 x 4 patch becomes free, costly or lethal."""
    rng = np.random.default_rng(11)
    worst, replans, reused = 0.0, 0, 0
    for _ in range(40):
        rows, cols = (int(v) for v in rng.integers(15, 45, size=2))
        data = rng.integers(0, 100, size=(rows, cols)).astype(np.int8)
        data[rng.random((rows, cols)) < 0.2] = 100
        data[rng.random((rows, cols)) < 0.03] = -1
        energy = dataclasses.replace(EnergyConfig(), terrain_weight=float(rng.choice([0.0, 8.0, 20.0])))
        free = np.flatnonzero((data >= 0) & (data < 100))
        start, goal = (int(i) for i in rng.choice(free, size=2, replace=False))
        planner = GroundPlanner(UNPRUNED, energy, clock=ManualClock())
        for plan_index in range(8):
            grid = CostGrid(data.copy(), RES, 0.0, 0.0)
            result = planner.plan(
                grid, grid.cell_to_world(*divmod(start, cols)), grid.cell_to_world(*divmod(goal, cols))
            )
            expected = dijkstra_reference(data, UNPRUNED, energy, RES, start)[goal]
            assert result.found == math.isfinite(expected), (plan_index, result.reason)
            replans += plan_index > 0
            if result.found:
                assert tuple(result.cells[0]) == divmod(start, cols) and tuple(result.cells[-1]) == divmod(
                    goal, cols
                )
                if expected > 0:
                    worst = max(worst, abs(result.energy_j - expected) / expected)
                reused += plan_index > 0 and result.expansions < rows * cols
                if len(result.cells) > 2:
                    start = int(result.cells[2][0] * cols + result.cells[2][1])
            else:
                assert result.reason is ReasonCode.NO_PATH
            row, col = rng.integers(0, rows), rng.integers(0, cols)
            data[row : row + 4, col : col + 4] = rng.choice([0, 40, 100, -1])
            data.flat[start] = data.flat[goal] = 0
    assert worst <= 1e-9
    assert replans == 40 * 7 and reused > replans // 2


def test_replanning_expands_less_than_a_fresh_search_and_finds_the_same_cost() -> None:
    rng = np.random.default_rng(2)
    data = np.clip(rng.normal(20, 15, size=(300, 300)), 0, 90).astype(np.int8)
    data[rng.random((300, 300)) < 0.1] = 100
    data[140:160, :] = 100  # a wall with a gap
    data[140:160, 200:205] = 0
    start, goal = (20, 30), (280, 270)
    data[start], data[goal] = 0, 0
    grid = CostGrid(data, RES, 0.0, 0.0)
    incremental = GroundPlanner(UNPRUNED, EnergyConfig(), clock=ManualClock())
    fresh = dataclasses.replace(UNPRUNED, incremental_replanning=False)
    ends = (grid.cell_to_world(*start), grid.cell_to_world(*goal))
    first = incremental.plan(grid, *ends)
    second = incremental.plan(grid, *ends)  # starts the kept search
    assert first.found and second.found
    assert abs(first.energy_j - second.energy_j) <= 1e-9 * first.energy_j
    changed = data.copy()
    changed[25:30, 35:45] = 100  # an obstacle appears just ahead of the robot
    grid = CostGrid(changed, RES, 0.0, 0.0)
    moved = (grid.cell_to_world(21, 31), ends[1])
    replan = incremental.plan(grid, *moved)
    full = GroundPlanner(fresh, EnergyConfig(), clock=ManualClock()).plan(grid, *moved)
    assert replan.found and full.found
    assert abs(replan.energy_j - full.energy_j) <= 1e-9 * full.energy_j
    assert replan.expansions < full.expansions / 5
    # Closing the gap of the wall leaves no way to the goal: NO_PATH, and reopening it finds one.
    closed = changed.copy()
    closed[140:160, 200:205] = 100
    assert incremental.plan(CostGrid(closed, RES, 0.0, 0.0), *moved).reason is ReasonCode.NO_PATH
    again = incremental.plan(grid, *moved)
    assert again.found and abs(again.energy_j - full.energy_j) <= 1e-9 * full.energy_j
