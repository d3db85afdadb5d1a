"""Incremental replanning (D* Lite): exactly the Dijkstra cost while the map changes and the robot moves."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from benchmarks.planning import dijkstra_reference
from m4bt.clock import ManualClock
from m4bt.config import EnergyConfig, PlannerConfig
from m4bt.planning.astar import GroundPlanner
from m4bt.planning.dstar_lite import _changed_cells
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


class JumpingClock(ManualClock):
    """Time that jumps by ``jump_s`` at the reading number ``jump_at`` (counted from arming)."""

    def __init__(self) -> None:
        super().__init__()
        self.readings = 0
        self.jump_at = -1
        self.jump_s = 0.0

    def arm(self, jump_at: int, jump_s: float) -> None:
        self.readings, self.jump_at, self.jump_s = 0, jump_at, jump_s

    def now(self) -> float:
        self.readings += 1
        if self.readings == self.jump_at:
            self.advance(self.jump_s)
        return super().now()


def test_a_kept_search_cut_by_the_budget_goes_on_at_the_next_plan_while_the_astar_answers() -> None:
    data = np.zeros((200, 200), dtype=np.int8)
    data[20:180, 100] = 100
    grid = CostGrid(data, RES, 0.0, 0.0)
    ends = (grid.cell_to_world(100, 5), grid.cell_to_world(100, 195))
    clock = JumpingClock()
    planner = dataclasses.replace(UNPRUNED, timeout_s=1.0, expansions_per_clock_check=500)
    incremental = GroundPlanner(planner, EnergyConfig(), clock=clock)
    first = incremental.plan(grid, *ends)
    assert first.found and first.expansions > 1000
    clock.arm(jump_at=2, jump_s=0.6)  # the first clock check of the kept search is past half the budget
    cut = incremental.plan(grid, *ends)
    assert cut.found and cut.expansions == first.expansions  # the A* answered, within the budget
    assert abs(cut.energy_j - first.energy_j) <= 1e-9 * first.energy_j
    resumed = incremental.plan(grid, *ends)  # the kept search goes on and finishes
    assert resumed.found and abs(resumed.energy_j - first.energy_j) <= 1e-9 * first.energy_j
    unchanged = incremental.plan(grid, *ends)
    assert unchanged.found and unchanged.expansions == 0
    assert abs(unchanged.energy_j - first.energy_j) <= 1e-9 * first.energy_j


def test_a_kept_search_left_inconsistent_is_dropped_and_the_astar_answers() -> None:
    """A repair that leaves cells inconsistent (as seen on long missions) must cost no more than
    the walk to the first of them, give the A*'s path, and be replaced by a fresh search."""
    data = np.zeros((60, 60), dtype=np.int8)
    data[10:50, 30] = 100
    grid = CostGrid(data, RES, 0.0, 0.0)
    ends = (grid.cell_to_world(30, 5), grid.cell_to_world(30, 55))
    planner = GroundPlanner(UNPRUNED, EnergyConfig(), clock=ManualClock())
    first = planner.plan(grid, *ends)
    assert first.found
    planner.plan(grid, *ends)  # the first replan starts the kept search
    kept = planner._incremental
    assert kept is not None
    # Spoil it: the cells beside the start claim a g no lower than the start's own, as stale
    # values do, so that the walk's first step does not fall.
    start = kept.start
    for offset in (
        -1,
        1,
        -kept.cols,
        kept.cols,
        -kept.cols - 1,
        -kept.cols + 1,
        kept.cols - 1,
        kept.cols + 1,
    ):
        kept.g[start + offset] = kept.g[start] + 1.0
    assert len(kept.cells()) == 0  # the walk stops at once
    again = planner.plan(grid, *ends)
    assert again.found and abs(again.energy_j - first.energy_j) <= 1e-9 * first.energy_j
    assert planner._incremental is None  # dropped: the next replan starts afresh
    fresh = planner.plan(grid, *ends)
    assert fresh.found and planner._incremental is not None and planner._incremental is not kept


@pytest.mark.parametrize("cells", [0, 1, 7, 8, 9, 17, 4_096, 1_004_004])
def test_the_changed_cells_of_two_maps_are_those_numpy_finds(cells: int) -> None:
    """The word-at-a-time comparison finds every changed cell, in order, at any length (the tail
    past the last whole word included), for a few changes, none, and a map that changed all over."""
    rng = np.random.default_rng(cells)
    old = rng.integers(0, 256, cells).astype(np.uint8)
    for changes in (0, min(cells, 3), min(cells, 3_000), cells):
        new = old.copy()
        where = rng.choice(cells, changes, replace=False) if changes else np.zeros(0, dtype=np.int64)
        new[where] += np.uint8(1)
        if cells and changes:
            new[-1] = old[-1] + np.uint8(1)  # the last cell: in the tail unless the length divides by 8
        np.testing.assert_array_equal(_changed_cells(old, new), np.flatnonzero(old != new))
