"""The world costmap: the thesis's T -> C map, warm-up, trusted crop, conservative resampling, edges."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
import torch

from m4bt.config import CostmapConfig
from m4bt.perception.costmap import Costmap, traversability_to_cost

FINE_M = 0.04
MAP_CELLS = 125
ROBOT_CORNER = (-62 * FINE_M, -62 * FINE_M)  # grid_origin of a 5 m map centred on a robot at (0, 0)
ROBOT_XY = (0.0, 0.0)


def make_costmap(**changes: Any) -> Costmap:
    return Costmap(dataclasses.replace(CostmapConfig(), **changes))


def warmed_up(**changes: Any) -> Costmap:
    """A costmap whose warm-up updates are spent (on an all-unknown layer)."""
    costmap = make_costmap(**changes)
    unknown = np.full((MAP_CELLS, MAP_CELLS), np.nan, np.float32)
    for _ in range(costmap.config.warmup_updates):
        assert costmap.update_from_elevation(unknown, *ROBOT_CORNER, FINE_M, ROBOT_XY).warmup
    return costmap


def layer(value: float) -> np.ndarray:
    return np.full((MAP_CELLS, MAP_CELLS), value, np.float32)


# ------------------------------------------------------------------------------ T -> C mapping
@pytest.mark.parametrize(
    ("traversability", "cost"),
    [
        (1.0, 0),
        (0.85, 0),  # T >= T_high costs 0
        (0.849, 0),  # floor(20 * 0.001 / 0.25) = 0
        (0.8, 4),
        (0.725, 10),
        (0.6, 20),  # T = T_crit: floor(20 * 0.25 / 0.25)
        (0.5999, 20),  # just below T_crit: floor(100 - 80 * 0.5999 / 0.6) = floor(20.013)
        (0.35, 53),  # floor(53.33)
        (0.3, 60),
        (np.float32(0.3), 60),  # 0.30000001 in float32: still 60
        (0.0075, 99),
        (0.0, 100),
        (1.7, 0),
        (-0.01, -1),  # T < 0 is unknown
        (math.nan, -1),
    ],
)
def test_cost_follows_the_thesis_piecewise_map(traversability: float, cost: int) -> None:
    assert int(traversability_to_cost(np.array([traversability]))[0]) == cost


def test_cost_map_keeps_the_input_kind_and_is_monotone() -> None:
    values = torch.linspace(0.0, 1.0, 10_001)
    costs = traversability_to_cost(values)
    assert isinstance(costs, torch.Tensor) and costs.dtype == torch.int8
    assert (costs[1:] <= costs[:-1]).all()  # never cheaper for a lower T
    as_array = traversability_to_cost(values.numpy().astype(np.float32))
    assert isinstance(as_array, np.ndarray) and as_array.dtype == np.int8
    assert as_array.min() == 0 and as_array.max() == 100


def test_cost_map_thresholds_come_from_the_config() -> None:
    config = dataclasses.replace(CostmapConfig(), traversable_threshold=0.9, critical_threshold=0.5)
    assert int(traversability_to_cost(np.array([0.89]), config)[0]) == 0  # floor(20 * 0.01 / 0.4)
    assert int(traversability_to_cost(np.array([0.86]), config)[0]) == 2
    assert int(traversability_to_cost(np.array([0.86]))[0]) == 0


# ---------------------------------------------------------------------------------- the grid
def test_new_costmap_is_all_fifty_with_occupancy_grid_metadata() -> None:
    grid = make_costmap().grid()
    assert grid.shape == (1000, 1000) and grid.data.dtype == np.int8
    assert (grid.data == 50).all()
    assert (grid.resolution_m, grid.origin_x_m, grid.origin_y_m) == (0.1, -50.0, -50.0)


def test_first_twenty_updates_are_warm_up() -> None:
    costmap = make_costmap()
    for index in range(1, 21):
        stats = costmap.update_from_elevation(layer(0.0), *ROBOT_CORNER, FINE_M, ROBOT_XY)
        assert stats.warmup and stats.update_index == index and stats.cells_written == 0
    assert (costmap.grid().data == 50).all()
    stats = costmap.update_from_elevation(layer(0.0), *ROBOT_CORNER, FINE_M, ROBOT_XY)
    assert not stats.warmup and stats.cells_written > 0
    assert costmap.updates_seen == 21


def test_only_the_central_three_metres_update_the_costmap() -> None:
    """Crop min(6 m, 5 m) minus 1 m each side: fine cells 25..99, x in [-1.48, 1.52)."""
    costmap = warmed_up()
    stats = costmap.update_from_elevation(layer(0.0), *ROBOT_CORNER, FINE_M, ROBOT_XY)
    written = np.argwhere(costmap.grid().data != 50)
    # Costmap cells wholly inside [-1.48, 1.52): x from -1.4 to 1.5, columns 486..500.
    assert written[:, 0].min() == written[:, 1].min() == 486
    assert written[:, 0].max() == written[:, 1].max() == 500 + 14
    assert stats.cells_written == 29 * 29 == len(written)
    assert (costmap.grid().data[486:515, 486:515] == 100).all()


def test_resampling_takes_the_highest_cost_of_the_fine_cells_it_covers() -> None:
    rng = np.random.default_rng(0)
    traversability = rng.uniform(0.0, 1.0, (MAP_CELLS, MAP_CELLS)).astype(np.float32)
    traversability[rng.random(traversability.shape) < 0.3] = np.nan
    costmap = warmed_up()
    costmap.update_from_elevation(traversability, *ROBOT_CORNER, FINE_M, ROBOT_XY)
    grid = costmap.grid()
    fine_cost = traversability_to_cost(traversability).astype(int)
    checked = 0
    for row in range(486, 515):
        for col in range(486, 515):
            x0, y0 = grid.cell_to_world(row, col)
            x0, y0 = x0 - 0.05, y0 - 0.05
            # Fine cells overlapping [x0, x0 + 0.1) x [y0, y0 + 0.1) by more than a hair.
            cols = [c for c in range(MAP_CELLS) if _overlap(ROBOT_CORNER[0] + c * FINE_M, x0)]
            rows = [r for r in range(MAP_CELLS) if _overlap(ROBOT_CORNER[1] + r * FINE_M, y0)]
            covered = fine_cost[np.ix_(rows, cols)]
            expected = covered.max() if (covered >= 0).any() else 50  # all unknown: left as it was
            assert grid.data[row, col] == expected
            checked += 1
    assert checked == 29 * 29


def _overlap(fine_lo: float, coarse_lo: float) -> bool:
    return min(fine_lo + FINE_M, coarse_lo + 0.1) - max(fine_lo, coarse_lo) > 1e-6


def test_one_bad_fine_cell_marks_every_coarse_cell_it_touches() -> None:
    traversability = layer(1.0)
    # Fine column 60 spans x in [-0.08, -0.04): inside costmap column 499 only; fine row 62 spans
    # y in [0.0, 0.04) inside row 500. Fine column 62 spans [0.0, 0.04): inside column 500.
    traversability[62, 60] = 0.0
    traversability[70, 54] = 0.3  # x in [-0.32, -0.28), y in [0.32, 0.36): columns 496 and 497, row 503
    costmap = warmed_up()
    costmap.update_from_elevation(traversability, *ROBOT_CORNER, FINE_M, ROBOT_XY)
    data = costmap.grid().data
    assert data[500, 499] == 100
    assert data[503, 496] == 60 and data[503, 497] == 60
    assert (data[486:515, 486:515] > 0).sum() == 3


def test_unknown_elevation_never_overwrites_known_cost() -> None:
    costmap = warmed_up()
    costmap.update_from_elevation(layer(0.3), *ROBOT_CORNER, FINE_M, ROBOT_XY)
    before = costmap.grid().data.copy()
    stats = costmap.update_from_elevation(layer(np.nan), *ROBOT_CORNER, FINE_M, ROBOT_XY)
    assert stats.cells_written == 0 and stats.cells_unknown == 29 * 29
    np.testing.assert_array_equal(costmap.grid().data, before)
    partly = layer(np.nan)
    partly[25:50, 25:50] = 1.0
    costmap.update_from_elevation(torch.from_numpy(partly), *ROBOT_CORNER, FINE_M, ROBOT_XY)
    data = costmap.grid().data
    assert data[487, 487] == 0  # known part now free
    assert data[510, 510] == 60  # unknown part kept the earlier cost


def test_writes_at_the_world_edge_are_clipped_and_counted() -> None:
    costmap = warmed_up()
    corner = (49.0 - 62 * FINE_M, 49.5 - 62 * FINE_M)  # robot at (49, 49.5): crop reaches 50.5 and 51
    stats = costmap.update_from_elevation(layer(0.0), *corner, FINE_M, ROBOT_XY)
    data = costmap.grid().data
    assert stats.cells_clipped > 0 and stats.cells_written > 0
    assert data[-1, -1] == 100 and data[-1, 980] == 100
    assert stats.cells_written == 24 * 19  # x from 47.6 to 50.0, y from 48.1 to 50.0
    assert stats.cells_written + stats.cells_clipped == 29 * 29
    outside = costmap.update_from_elevation(layer(0.0), 80.0, -200.0, FINE_M, ROBOT_XY)
    assert outside.cells_written == 0 and outside.cells_clipped > 0


def test_planner_views_normalised_cost_and_lethal_mask() -> None:
    costmap = warmed_up(initial_cost=-1)
    traversability = layer(1.0)
    traversability[40:60, 40:60] = 0.0
    traversability[70:80, 70:80] = 0.3
    costmap.update_from_elevation(traversability, *ROBOT_CORNER, FINE_M, ROBOT_XY)
    terrain = costmap.terrain_cost()
    lethal = costmap.lethal_mask()
    data = costmap.grid().data
    assert terrain.dtype == np.float32
    np.testing.assert_allclose(terrain[data >= 0], data[data >= 0] / 100.0)
    assert np.isnan(terrain[data < 0]).all() and (data < 0).sum() == 1000 * 1000 - 29 * 29
    np.testing.assert_array_equal(lethal, data >= 100)
    assert lethal.sum() > 0 and not lethal[data == 60].any()
    assert costmap.lethal_mask(lethal_cost=60).sum() > lethal.sum()


def test_grid_snapshot_is_read_only_and_stable() -> None:
    costmap = warmed_up()
    first = costmap.grid()
    assert costmap.grid() is first  # unchanged grid: no new copy
    with pytest.raises(ValueError):
        first.data[0, 0] = 3
    costmap.update_from_elevation(layer(0.0), *ROBOT_CORNER, FINE_M, ROBOT_XY)
    assert (first.data == 50).all() and costmap.grid() is not first


def test_a_crop_that_leaves_nothing_is_a_clear_error() -> None:
    costmap = warmed_up(edge_buffer_m=2.5)
    with pytest.raises(ValueError, match="leaves nothing"):
        costmap.update_from_elevation(layer(1.0), *ROBOT_CORNER, FINE_M, ROBOT_XY)


def test_clearing_round_a_point_sets_those_cells_back_to_the_initial_cost() -> None:
    costmap = make_costmap()
    for _ in range(21):
        costmap.update_from_elevation(layer(0.0), *ROBOT_CORNER, FINE_M, ROBOT_XY)
    before = costmap.grid()
    written = before.data != 50
    assert written.any()
    cleared = costmap.clear_within(0.0, 0.0, 0.5)
    after = costmap.grid()
    assert after is not before  # a new snapshot: readers see the change
    xs = after.origin_x_m + (np.arange(after.shape[1]) + 0.5) * after.resolution_m
    ys = after.origin_y_m + (np.arange(after.shape[0]) + 0.5) * after.resolution_m
    inside = np.hypot(xs[None, :], ys[:, None]) <= 0.5
    assert cleared == int(inside.sum()) > 0
    assert (after.data[inside] == 50).all()
    assert np.array_equal(after.data[~inside], before.data[~inside])
    assert costmap.clear_within(400.0, 0.0, 1.0) == 0  # off the grid: nothing


# ------------------------------------------------------------------------------ the fine detail
def test_the_detail_keeps_the_fine_costs_where_they_were_seen() -> None:
    """The grid's ``detail`` holds the traversability layer's own 0.04 m costs, aligned with the
    world (the elevation map's cells are), so that the controller's footprint check reads where an
    obstacle's band really ends, not where the max-pooled 0.1 m cell does."""
    rng = np.random.default_rng(1)
    traversability = rng.uniform(0.0, 1.0, (MAP_CELLS, MAP_CELLS)).astype(np.float32)
    traversability[rng.random(traversability.shape) < 0.3] = np.nan
    costmap = warmed_up()
    assert costmap.grid().detail is None  # nothing seen yet: no detail to give
    costmap.update_from_elevation(traversability, *ROBOT_CORNER, FINE_M, ROBOT_XY)
    detail = costmap.grid().detail
    assert detail is not None and detail.resolution_m == FINE_M
    assert (detail.origin_x_m, detail.origin_y_m) == (-50.0, -50.0)
    fine_cost = traversability_to_cost(traversability)
    crop = round((3.0) / FINE_M)  # the trusted crop: 3 m of the 5 m map
    first = (MAP_CELLS - crop) // 2
    row0, col0 = detail.world_to_cell(
        ROBOT_CORNER[0] + (first + 0.5) * FINE_M, ROBOT_CORNER[1] + (first + 0.5) * FINE_M
    )
    window = detail.data[row0 : row0 + crop, col0 : col0 + crop]
    expected = fine_cost[first : first + crop, first : first + crop]
    assert np.array_equal(window, np.where(expected >= 0, expected, -1))
    outside = np.ones(detail.shape, dtype=bool)
    outside[row0 : row0 + crop, col0 : col0 + crop] = False
    assert (detail.data[outside] == -1).all()  # nothing beyond the crop, nothing unseen written
    # A later update with unknown cells keeps what was seen there.
    costmap.update_from_elevation(layer(np.nan), *ROBOT_CORNER, FINE_M, ROBOT_XY)
    assert np.array_equal(costmap.grid().detail.data[row0 : row0 + crop, col0 : col0 + crop], window)


def test_clearing_and_the_footprint_clear_the_detail_too() -> None:
    from m4bt.perception.costmap import FootprintClearing

    costmap = warmed_up()
    costmap.update_from_elevation(layer(0.0), *ROBOT_CORNER, FINE_M, ROBOT_XY)
    detail = costmap.grid().detail
    assert detail is not None and (detail.data[1230:1270, 1230:1270] == 100).all()
    cleared = FootprintClearing(0.235).apply(costmap.grid(), 0.0, 0.0)
    assert cleared.detail is not None
    row, col = cleared.detail.world_to_cell(0.0, 0.0)
    assert cleared.detail.data[row, col] == 0 and cleared.detail.data[row, col + 10] == 100
    costmap.clear_within(0.0, 0.0, 0.5)
    after = costmap.grid().detail
    assert after is not None
    xs = after.origin_x_m + (np.arange(1230, 1270) + 0.5) * FINE_M
    inside = np.hypot(xs[None, :], xs[:, None]) <= 0.5
    assert (after.data[1230:1270, 1230:1270][inside] == -1).all()  # unseen again
    assert (after.data[1230:1270, 1230:1270][~inside] == 100).all()


# ------------------------------------------------------------------------------ the nearer view wins
def cost_at(costmap: Costmap, x_m: float, y_m: float, detail: bool = False) -> int:
    grid = costmap.grid()
    if detail:
        assert grid.detail is not None
        grid = grid.detail
    row, col = grid.world_to_cell(x_m, y_m)
    return int(grid.data[row, col])


def test_a_cost_seen_from_near_is_not_lowered_from_farther_away() -> None:
    """Cell (0, 0) is seen as a steep slope (T = 0.2) with the robot 0.5 m from it; a later view
    from 1.2 m that calls it free does not replace that, in the grid and in its detail alike; a
    view from 0.5 m does."""
    costmap = warmed_up()
    first = costmap.update_from_elevation(layer(0.2), *ROBOT_CORNER, FINE_M, (0.5, 0.0))
    steep = int(traversability_to_cost(np.float32(0.2)))
    assert cost_at(costmap, 0.0, 0.0) == steep and cost_at(costmap, 0.0, 0.0, detail=True) == steep
    farther = costmap.update_from_elevation(layer(1.0), *ROBOT_CORNER, FINE_M, (1.2, 0.0))
    assert cost_at(costmap, 0.0, 0.0) == steep and cost_at(costmap, 0.0, 0.0, detail=True) == steep
    # Cells nearer the robot's second position than its first take the new view.
    assert cost_at(costmap, 1.4, 0.0) == 0
    assert farther.cells_kept_nearer > 0
    assert farther.cells_written + farther.cells_kept_nearer == first.cells_written
    costmap.update_from_elevation(layer(1.0), *ROBOT_CORNER, FINE_M, (0.5, 0.0))
    assert cost_at(costmap, 0.0, 0.0) == 0 and cost_at(costmap, 0.0, 0.0, detail=True) == 0


def test_an_obstacle_is_written_from_any_distance() -> None:
    """Floor seen from right above (0 m) still takes an obstacle seen 1.4 m away: something put
    down on the robot's old path is not hidden by the nearer view of the floor before it."""
    costmap = warmed_up()
    costmap.update_from_elevation(layer(1.0), *ROBOT_CORNER, FINE_M, (0.0, 0.0))
    costmap.update_from_elevation(layer(0.0), *ROBOT_CORNER, FINE_M, (1.4, 0.0))
    assert cost_at(costmap, 0.0, 0.0) == 100 and cost_at(costmap, 0.0, 0.0, detail=True) == 100
    # It is cleared again only from a view no farther than the one it was seen from.
    costmap.update_from_elevation(layer(1.0), *ROBOT_CORNER, FINE_M, (0.0, 1.45))
    assert cost_at(costmap, 0.0, 0.0) == 100
    costmap.update_from_elevation(layer(1.0), *ROBOT_CORNER, FINE_M, (0.0, 1.0))
    assert cost_at(costmap, 0.0, 0.0) == 0


def test_a_cleared_cell_takes_the_next_view_from_any_distance() -> None:
    costmap = warmed_up()
    costmap.update_from_elevation(layer(0.0), *ROBOT_CORNER, FINE_M, (0.2, 0.0))
    costmap.clear_within(0.0, 0.0, 0.3)
    costmap.update_from_elevation(layer(1.0), *ROBOT_CORNER, FINE_M, (1.4, 0.0))
    assert cost_at(costmap, 0.0, 0.0) == 0 and cost_at(costmap, 0.0, 0.0, detail=True) == 0
    # Outside the cleared disc the nearer view of the obstacle holds.
    assert cost_at(costmap, -0.6, 0.0) == 100 and cost_at(costmap, -0.6, 0.0, detail=True) == 100


def test_a_large_slack_restores_the_last_view_wins() -> None:
    costmap = warmed_up(nearer_view_slack_m=100.0)
    costmap.update_from_elevation(layer(0.0), *ROBOT_CORNER, FINE_M, (0.0, 0.0))
    costmap.update_from_elevation(layer(1.0), *ROBOT_CORNER, FINE_M, (1.4, 1.4))
    assert cost_at(costmap, 0.0, 0.0) == 0 and cost_at(costmap, -1.4, -1.4) == 0
