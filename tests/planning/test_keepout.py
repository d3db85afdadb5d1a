"""Keep-outs: discs painted lethal for the ground planner, and the point ahead on a path."""

from __future__ import annotations

import numpy as np
import pytest

from m4bt.config import EnergyConfig, PlannerConfig
from m4bt.planning.astar import GroundPlanner
from m4bt.planning.keepout import point_ahead, with_keepouts
from m4bt.types import CostGrid


def corridor(width_cells: int) -> CostGrid:
    """A corridor along x, ``width_cells`` wide, walled by lethal cells (0.1 m grid, 6 m x 2 m)."""
    data = np.full((20, 60), 100, dtype=np.int8)
    low = 10 - width_cells // 2
    data[low : low + width_cells, :] = 0
    return CostGrid(data, 0.1, 0.0, 0.0)


def test_a_keepout_closes_a_narrow_passage_and_a_wide_one_is_bent_round() -> None:
    planner = GroundPlanner(PlannerConfig(), EnergyConfig())
    start, goal = (0.35, 1.05), (5.65, 1.05)
    narrow = corridor(3)
    assert planner.plan(narrow, start, goal).found
    assert not planner.plan(with_keepouts(narrow, [(3.0, 1.05, 0.3)]), start, goal).found
    wide = corridor(12)
    bent = planner.plan(with_keepouts(wide, [(3.0, 1.05, 0.3)]), start, goal)
    assert bent.found
    assert np.hypot(bent.waypoints[:, 0] - 3.0, bent.waypoints[:, 1] - 1.05).min() > 0.3 - 0.05 - 1e-9


def test_painting_copies_the_grid_and_ignores_discs_off_it() -> None:
    grid = corridor(12)
    assert with_keepouts(grid, []) is grid
    assert with_keepouts(grid, [(50.0, 50.0, 0.3)]) is grid
    painted = with_keepouts(grid, [(3.05, 1.05, 0.11)])
    assert painted is not grid and painted.data[10, 30] == 100 and grid.data[10, 30] == 0
    assert int((painted.data != grid.data).sum()) == 5  # the centre and its four neighbours


def test_the_point_ahead_on_a_path() -> None:
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    assert point_ahead(path, 0.2, 0.1, 0.5) == pytest.approx((0.7, 0.0))
    assert point_ahead(path, 0.9, 0.0, 0.5) == pytest.approx((1.0, 0.4))
    assert point_ahead(path, 1.0, 1.9, 0.5) == pytest.approx((1.0, 2.0))  # past the end: the end
    assert point_ahead(np.array([[2.0, 3.0]]), 0.0, 0.0, 0.5) == (2.0, 3.0)
