"""Passages that the costmap's max-pooling closes and its fine detail keeps open (m4bt.planning.passages)."""

from __future__ import annotations

import numpy as np
import pytest

from m4bt.config import M4Config, apply_overrides
from m4bt.planning.modes import ModeSelector
from m4bt.planning.passages import fine_cells_inside, open_passages
from m4bt.planning.service import PlanningService
from m4bt.types import CostGrid

COARSE_M, FINE_M = 0.1, 0.04
SIDE_M = 4.0
WALL_X_M = (1.8, 2.2)
"""A wall across the whole map between these x; the only way through is the band below."""
BAND_Y_M = (1.96, 2.04)
"""The free band for the robot's centre through the wall: two fine cells (centres 1.98 and 2.02),
about the band of a gap 0.12 m wider than the robot."""


def max_pooled(fine: np.ndarray) -> np.ndarray:
    """The coarse costs as the perception writes them: the highest cost of the fine cells that
    overlap each coarse cell."""
    cells = round(SIDE_M / COARSE_M)
    coarse = np.zeros((cells, cells), dtype=np.int8)

    def overlapping(index: int) -> slice:
        first = int(index * COARSE_M / FINE_M + 1e-9)
        return slice(first, int(np.ceil((index + 1) * COARSE_M / FINE_M - 1e-9)))

    for row in range(cells):
        for col in range(cells):
            coarse[row, col] = fine[overlapping(row), overlapping(col)].max()
    return coarse


def walled_map(band_cost: int = 0) -> CostGrid:
    """A 4 m x 4 m costmap with its fine detail: free floor, the wall lethal, the band ``band_cost``."""
    cells = round(SIDE_M / FINE_M)
    centres = (np.arange(cells) + 0.5) * FINE_M
    in_wall = (centres >= WALL_X_M[0]) & (centres <= WALL_X_M[1])
    in_band = (centres > BAND_Y_M[0]) & (centres < BAND_Y_M[1])
    fine = np.zeros((cells, cells), dtype=np.int8)
    fine[:, in_wall] = 100
    fine[np.ix_(in_band, in_wall)] = band_cost
    detail = CostGrid(fine, FINE_M, 0.0, 0.0)
    return CostGrid(max_pooled(fine), COARSE_M, 0.0, 0.0, detail=detail)


def config(**planner: object) -> M4Config:
    return apply_overrides(M4Config(), {"planner": {"lethal_cost": 81, **planner}})


def test_fine_cells_inside_a_coarse_cell_are_those_whose_centre_it_holds() -> None:
    first, count = fine_cells_inside(0.0, COARSE_M, 0.0, FINE_M, np.arange(4))
    # centres 0.02 0.06 | 0.10 0.14 0.18 | 0.22 0.26 | 0.30 0.34 0.38
    assert first.tolist() == [0, 2, 5, 7] and count.tolist() == [2, 3, 2, 3]


def test_the_max_pooled_map_closes_the_band() -> None:
    grid = walled_map()
    wall_cols = slice(round(WALL_X_M[0] / COARSE_M), round(WALL_X_M[1] / COARSE_M))
    assert (grid.data[:, wall_cols] >= 81).all()  # every cell of the wall, the band's included
    closed = PlanningService(config(open_passages=False)).plan(grid, (1.0, 2.0), (3.0, 2.0))
    assert not closed.found


def test_the_search_goes_through_the_band_and_its_path_is_judged_on_the_opened_grid() -> None:
    grid = walled_map()
    plan = PlanningService(config()).plan(grid, (1.0, 1.0), (3.0, 3.0))
    assert plan.found and plan.grid is not None
    waypoints = plan.waypoints
    in_wall = (waypoints[:, 0] > WALL_X_M[0]) & (waypoints[:, 0] < WALL_X_M[1])
    assert in_wall.any()
    assert np.abs(waypoints[in_wall, 1] - 2.0).max() <= 0.071  # a coarse centre beside the band
    # The leaves judge the path on the grid the search ran on; the max-pooled one calls it blocked.
    selector = ModeSelector(M4Config().modes, M4Config().energy, M4Config().flight)
    assert not selector.impassable(plan, plan.grid)
    assert selector.impassable(plan, grid)


def test_only_cells_below_the_controllers_band_open() -> None:
    """A band at the controller's obstacle band (cost 33, T at 0.5) stays closed: the footprint
    check sees it as the edge of an obstacle. One just below opens, at its own cost."""
    band = M4Config().controller.obstacle_band_cost
    grid = walled_map(band_cost=band)
    assert open_passages(grid, 81, band) is grid
    assert not PlanningService(config()).plan(grid, (1.0, 2.0), (3.0, 2.0)).found
    opened = open_passages(walled_map(band_cost=band - 1), 81, band)
    changed = opened.data != walled_map().data
    assert changed.any() and (opened.data[changed] == band - 1).all()
    assert PlanningService(config()).plan(walled_map(band_cost=band - 1), (1.0, 2.0), (3.0, 2.0)).found


def test_unknown_fine_cells_open_nothing() -> None:
    grid = walled_map(band_cost=-1)
    assert open_passages(grid, 81, 33) is grid


def test_a_keepout_zone_over_the_band_stays_closed() -> None:
    zone = [[1.7, 1.8], [2.3, 1.8], [2.3, 2.2], [1.7, 2.2]]
    service = PlanningService(config(keepout_zones_m=[zone]))
    assert not service.plan(walled_map(), (1.0, 2.0), (3.0, 2.0)).found


def test_a_grid_without_detail_is_searched_as_it_is() -> None:
    grid = walled_map()
    coarse_only = CostGrid(grid.data, grid.resolution_m, grid.origin_x_m, grid.origin_y_m)
    assert open_passages(coarse_only, 81, 33) is coarse_only
    plan = PlanningService(config()).plan(coarse_only, (1.0, 2.0), (3.0, 2.0))
    assert not plan.found and plan.grid is None


@pytest.mark.parametrize("lethal_cost", [81, 100])
def test_opened_cells_are_free_and_the_rest_is_unchanged(lethal_cost: int) -> None:
    grid = walled_map()
    opened = open_passages(grid, lethal_cost, 33)
    changed = opened.data != grid.data
    assert changed.any() and (opened.data[changed] == 0).all()
    assert opened.detail is None
    rows = np.nonzero(changed)[0]
    centres_y = (rows + 0.5) * COARSE_M
    assert np.all(np.abs(centres_y - 2.0) < 0.1)  # the two coarse rows whose cells hold the band
