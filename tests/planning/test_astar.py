"""GroundPlanner: exactness against a Dijkstra reference, reasons for bad input, time budget."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from benchmarks.planning import dijkstra_reference, textbook_astar
from m4bt.clock import ManualClock
from m4bt.config import EnergyConfig, PlannerConfig
from m4bt.planning import astar
from m4bt.planning.astar import GroundPlanner
from m4bt.planning.energy import cost_table, path_metrics
from m4bt.types import CostGrid, PlanResult, ReasonCode

ENERGY = EnergyConfig()
PLANNER = PlannerConfig()
RES = 0.1


def grid_of(data: np.ndarray) -> CostGrid:
    return CostGrid(np.asarray(data), RES, -1.0, 2.0)


def centre(grid: CostGrid, row: int, col: int) -> tuple[float, float]:
    return grid.cell_to_world(row, col)


def random_map(rng: np.random.Generator) -> np.ndarray:
    rows, cols = rng.integers(8, 36, size=2)
    data = rng.integers(0, 100, size=(rows, cols)).astype(np.int8)
    data[rng.random((rows, cols)) < rng.uniform(0.0, 0.35)] = 100
    data[rng.random((rows, cols)) < 0.05] = -1
    return data


def test_path_cost_equals_dijkstra_on_100_random_maps() -> None:
    rng = np.random.default_rng(7)
    found = 0
    for trial in range(100):
        data = random_map(rng)
        planner = dataclasses.replace(
            PLANNER, prune_path=False, unknown_policy="lethal" if trial % 4 == 0 else "cost"
        )
        energy = dataclasses.replace(ENERGY, terrain_weight=float(rng.choice([0.0, 1.0, 8.0, 20.0])))
        table = cost_table(planner)
        free = np.flatnonzero(table[data.view(np.uint8).ravel()] >= 0)
        if free.size < 2:
            continue
        start, goal = rng.choice(free, size=2, replace=False)
        grid = grid_of(data)
        cols = data.shape[1]
        result = GroundPlanner(planner, energy).plan(
            grid, centre(grid, *divmod(int(start), cols)), centre(grid, *divmod(int(goal), cols))
        )
        expected = dijkstra_reference(data, planner, energy, RES, int(start))[goal]
        if math.isinf(expected):
            assert result.reason is ReasonCode.NO_PATH
            continue
        found += 1
        assert result.found
        assert result.energy_j == pytest.approx(expected, rel=1e-9)
        cells = result.cells
        assert tuple(cells[0]) == divmod(int(start), cols) and tuple(cells[-1]) == divmod(int(goal), cols)
        assert np.all(np.abs(np.diff(cells, axis=0)).max(axis=1) == 1)
    assert found >= 60


def test_queue_pool_grows_when_it_runs_out(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(3)
    data = rng.integers(0, 60, size=(60, 60)).astype(np.int8)
    grid = grid_of(data)
    planner = dataclasses.replace(PLANNER, prune_path=False)
    ends = (centre(grid, 0, 0), centre(grid, 59, 59))
    roomy = GroundPlanner(planner, ENERGY).plan(grid, *ends)
    monkeypatch.setattr(astar, "INITIAL_POOL_FRACTION", 0.0)
    cramped = GroundPlanner(planner, ENERGY).plan(grid, *ends)
    assert cramped.found
    assert cramped.energy_j == roomy.energy_j
    expected = dijkstra_reference(data, planner, ENERGY, RES, 0)[59 * 60 + 59]
    assert cramped.energy_j == pytest.approx(expected, rel=1e-9)


def test_textbook_baseline_finds_the_same_cost() -> None:
    rng = np.random.default_rng(5)
    for _ in range(5):
        data = random_map(rng)
        free = np.flatnonzero((data >= 0) & (data < 100))
        start, goal = rng.choice(free, size=2, replace=False)
        grid = grid_of(data)
        cols = data.shape[1]
        ends = (centre(grid, *divmod(int(start), cols)), centre(grid, *divmod(int(goal), cols)))
        ours = GroundPlanner(dataclasses.replace(PLANNER, prune_path=False), ENERGY).plan(grid, *ends)
        cells, cost = textbook_astar(grid, *ends, PLANNER, ENERGY)
        if not ours.found:
            assert cells == [] and cost == math.inf
            continue
        assert cost == pytest.approx(ours.energy_j, rel=1e-9)
        assert cells[0] == tuple(ours.cells[0]) and cells[-1] == tuple(ours.cells[-1])


def test_pruned_path_is_never_worse_than_the_cell_path() -> None:
    rng = np.random.default_rng(11)
    for _ in range(40):
        data = random_map(rng)
        data[data > 0] = np.where(rng.random(np.count_nonzero(data > 0)) < 0.5, 0, data[data > 0])
        free = np.flatnonzero((data >= 0) & (data < 100))
        start, goal = rng.choice(free, size=2, replace=False)
        grid = grid_of(data)
        cols = data.shape[1]
        ends = (centre(grid, *divmod(int(start), cols)), centre(grid, *divmod(int(goal), cols)))
        dense = GroundPlanner(dataclasses.replace(PLANNER, prune_path=False), ENERGY).plan(grid, *ends)
        pruned = GroundPlanner(PLANNER, ENERGY).plan(grid, *ends)
        if not dense.found:
            continue
        assert len(pruned.waypoints) <= len(dense.waypoints)
        assert pruned.energy_j <= dense.energy_j * (1 + 1e-9)
        assert pruned.terrain_cost <= dense.terrain_cost * (1 + 1e-9) + 1e-9
        assert pruned.max_cost <= dense.max_cost
        assert pruned.length_m <= dense.length_m + 1e-9
        assert not path_metrics(grid, pruned.waypoints, ENERGY, PLANNER).blocked
        np.testing.assert_allclose(pruned.waypoints[[0, -1]], dense.waypoints[[0, -1]])


def test_straight_corridor_prunes_to_two_waypoints() -> None:
    data = np.full((5, 40), 100, dtype=np.int8)
    data[1:4, :] = 0
    grid = grid_of(data)
    result = GroundPlanner(PLANNER, ENERGY).plan(grid, centre(grid, 2, 0), centre(grid, 2, 39))
    assert result.found
    assert len(result.waypoints) == 2
    assert result.length_m == pytest.approx(3.9)
    assert result.energy_j == pytest.approx(3.9 * 150.0)
    assert result.terrain_cost == 0.0


def test_detours_around_a_costly_patch_only_when_terrain_is_weighted() -> None:
    data = np.zeros((30, 30), dtype=np.int8)
    data[5:25, 10:20] = 80
    grid = grid_of(data)
    ends = (centre(grid, 15, 2), centre(grid, 15, 27))
    occupancy = GroundPlanner(PLANNER, dataclasses.replace(ENERGY, terrain_weight=0.0)).plan(grid, *ends)
    aware = GroundPlanner(PLANNER, dataclasses.replace(ENERGY, terrain_weight=8.0)).plan(grid, *ends)
    assert occupancy.length_m == pytest.approx(2.5)
    assert occupancy.terrain_cost == pytest.approx(10 * 0.8)
    assert aware.terrain_cost == 0.0
    assert aware.length_m > occupancy.length_m
    assert aware.energy_j < occupancy.energy_j * (1 + 8.0 * 0.8)


def plan(data: np.ndarray, start: tuple[float, float], goal: tuple[float, float], **changes) -> PlanResult:
    return GroundPlanner(dataclasses.replace(PLANNER, **changes), ENERGY).plan(grid_of(data), start, goal)


def test_all_lethal_map_gives_start_lethal() -> None:
    data = np.full((10, 10), 100, dtype=np.int8)
    grid = grid_of(data)
    result = plan(data, centre(grid, 1, 1), centre(grid, 8, 8))
    assert result.reason is ReasonCode.START_LETHAL
    assert result.waypoints.shape == (0, 2)


def test_walled_in_goal_gives_no_path() -> None:
    data = np.zeros((12, 12), dtype=np.int8)
    data[5:10, 5] = data[5:10, 9] = data[5, 5:10] = data[9, 5:10] = 100
    grid = grid_of(data)
    result = plan(data, centre(grid, 1, 1), centre(grid, 7, 7))
    assert result.reason is ReasonCode.NO_PATH
    assert result.expansions > 0


def test_goal_and_start_outside_or_not_finite() -> None:
    data = np.zeros((10, 10), dtype=np.int8)
    grid = grid_of(data)
    inside = centre(grid, 3, 3)
    assert plan(data, inside, (100.0, 0.0)).reason is ReasonCode.GOAL_OUT_OF_MAP
    assert plan(data, inside, (math.nan, 3.0)).reason is ReasonCode.GOAL_OUT_OF_MAP
    assert plan(data, (-5.0, 2.5), inside).reason is ReasonCode.START_OUT_OF_MAP
    assert plan(data, (math.inf, 2.5), inside).reason is ReasonCode.START_OUT_OF_MAP
    assert plan(data, (0.0, 2.5, 1.0), inside).reason is ReasonCode.START_OUT_OF_MAP  # type: ignore[arg-type]
    assert plan(data, inside, ("x", 2.5)).reason is ReasonCode.GOAL_OUT_OF_MAP  # type: ignore[arg-type]


def test_goal_on_the_map_edge() -> None:
    data = np.zeros((10, 10), dtype=np.int8)
    grid = grid_of(data)
    right_edge_x = grid.origin_x_m + 10 * RES
    top_edge_y = grid.origin_y_m + 10 * RES
    result = plan(data, centre(grid, 0, 0), (right_edge_x - 1e-6, top_edge_y - 1e-6))
    assert result.found
    assert tuple(result.cells[-1]) == (9, 9)
    assert plan(data, centre(grid, 0, 0), (right_edge_x, 2.5)).reason is ReasonCode.GOAL_OUT_OF_MAP


def test_lethal_goal_is_reported_or_snapped() -> None:
    data = np.zeros((10, 10), dtype=np.int8)
    data[6:9, 6:9] = 100
    grid = grid_of(data)
    assert plan(data, centre(grid, 0, 0), centre(grid, 7, 7)).reason is ReasonCode.GOAL_LETHAL
    snapped = plan(data, centre(grid, 0, 0), centre(grid, 7, 7), goal_snap_radius_m=0.25)
    assert snapped.found
    assert max(abs(snapped.cells[-1] - np.array([7, 7]))) == 2
    assert plan(data, centre(grid, 0, 0), centre(grid, 7, 7), goal_snap_radius_m=0.1).reason is (
        ReasonCode.GOAL_LETHAL
    )


def test_start_equal_to_goal_is_a_one_cell_path() -> None:
    data = np.zeros((10, 10), dtype=np.int8)
    data[4, 4] = 60
    grid = grid_of(data)
    result = plan(data, centre(grid, 4, 4), (centre(grid, 4, 4)[0] + 0.03, centre(grid, 4, 4)[1]))
    assert result.found
    assert result.waypoints.shape == (1, 2)
    assert result.length_m == 0.0 and result.energy_j == 0.0
    assert result.max_cost == 60


def test_unknown_cells_follow_the_policy() -> None:
    data = np.zeros((9, 20), dtype=np.int8)
    data[:, 10] = -1
    grid = grid_of(data)
    ends = (centre(grid, 4, 2), centre(grid, 4, 17))
    crossing = plan(data, *ends)
    assert crossing.found and crossing.max_cost == PLANNER.unknown_cost
    assert plan(data, *ends, unknown_policy="lethal").reason is ReasonCode.NO_PATH


def test_invalid_cell_values_are_lethal_and_counted() -> None:
    data = np.zeros((9, 20), dtype=np.float64)
    data[:, 10] = np.nan
    data[0, 0] = 250.0
    data[1, 0] = -7.0
    data[2, 0] = 3.5
    grid = grid_of(data)
    result = plan(data, centre(grid, 4, 2), centre(grid, 4, 17))
    assert result.reason is ReasonCode.NO_PATH
    assert result.invalid_cells == 9 + 3
    int8_data = np.zeros((9, 20), dtype=np.int8)
    int8_data[:, 10] = 120
    int8_data[3, 3] = -50
    result = plan(int8_data, centre(grid, 4, 2), centre(grid, 4, 17))
    assert result.reason is ReasonCode.NO_PATH
    assert result.invalid_cells == 10


@pytest.mark.parametrize(
    ("grid", "message"),
    [
        (CostGrid(np.zeros((0, 4), dtype=np.int8), RES, 0.0, 0.0), "non-empty 2-D"),
        (CostGrid(np.zeros(16, dtype=np.int8), RES, 0.0, 0.0), "non-empty 2-D"),
        (CostGrid(np.zeros((4, 4), dtype=np.int8), 0.0, 0.0, 0.0), "resolution_m"),
        (CostGrid(np.zeros((4, 4), dtype=np.int8), RES, math.nan, 0.0), "origin"),
        (CostGrid(np.full((4, 4), "a"), RES, 0.0, 0.0), "numeric"),
    ],
)
def test_malformed_grid_raises_a_clear_error(grid: CostGrid, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        GroundPlanner(PLANNER, ENERGY).plan(grid, (0.05, 0.05), (0.15, 0.15))


class SteppingClock(ManualClock):
    """Each reading advances time by ``step_s``: a search that reads it often runs out of time."""

    def __init__(self, step_s: float) -> None:
        super().__init__()
        self.step_s = step_s

    def now(self) -> float:
        self.advance(self.step_s)
        return super().now()


def test_time_budget_gives_timeout() -> None:
    data = np.zeros((200, 200), dtype=np.int8)
    data[20:180, 100] = 100
    grid = grid_of(data)
    ends = (centre(grid, 100, 5), centre(grid, 100, 195))
    planner = dataclasses.replace(PLANNER, timeout_s=1.0, expansions_per_clock_check=50)
    slow = GroundPlanner(planner, ENERGY, clock=SteppingClock(0.3)).plan(grid, *ends)
    assert slow.reason is ReasonCode.TIMEOUT
    assert 0 < slow.expansions <= 4 * 50
    relaxed = GroundPlanner(planner, ENERGY, clock=ManualClock()).plan(grid, *ends)
    assert relaxed.found
    assert relaxed.planning_time_s == 0.0
