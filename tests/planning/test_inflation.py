"""Obstacle inflation: the profile, the spread (against a brute-force reference), the planner's use."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from scipy import ndimage

from m4bt.config import EnergyConfig, PlannerConfig
from m4bt.planning.astar import GroundPlanner
from m4bt.planning.energy import cost_table, path_metrics, value_codes
from m4bt.planning.inflation import inflate_codes, inflation_profile
from m4bt.planning.raster import UNKNOWN_CODE
from m4bt.types import CostGrid

RES = 0.1
INFLATED = dataclasses.replace(
    PlannerConfig(), inflation_radius_m=0.4, inflation_cost=40, inflation_decay_per_m=8.0
)


def test_profile_falls_with_distance_and_ends_at_the_radius() -> None:
    profile = inflation_profile(INFLATED, RES)
    assert profile.shape == (9, 9)
    centre = 4
    assert profile[centre, centre] == 0  # the impassable cell itself is not inflated
    assert profile[centre, centre + 1] == 40
    assert profile[centre, centre + 2] == math.floor(40 * math.exp(-8.0 * 0.1))
    assert profile[centre, centre + 4] == math.floor(40 * math.exp(-8.0 * 0.3))
    assert profile[centre + 3, centre + 3] == 0  # 0.42 m: beyond the radius
    assert inflation_profile(PlannerConfig(), RES).size == 0  # off by default (the thesis's planner)


def brute_force(codes: np.ndarray, planner: PlannerConfig) -> np.ndarray:
    """Every passable cell raised to C_infl of its distance to the nearest impassable cell."""
    table = cost_table(planner)
    blocked = table[codes] < 0
    out = codes.copy()
    if not blocked.any():
        return out
    distance_m = ndimage.distance_transform_edt(~blocked) * RES
    inflation = np.floor(
        planner.inflation_cost * np.exp(-planner.inflation_decay_per_m * (distance_m - RES)) + 1e-9
    )
    inflation[(distance_m > planner.inflation_radius_m + 1e-9) | blocked] = 0
    raise_it = ~blocked & (inflation > table[codes])
    out[raise_it] = inflation[raise_it].astype(np.uint8)
    return out


@pytest.mark.parametrize("seed", range(20))
def test_spreading_from_boundary_cells_equals_stamping_every_impassable_cell(seed: int) -> None:
    rng = np.random.default_rng(seed)
    data = rng.integers(0, 30, size=(40, 50)).astype(np.int8)
    data[rng.random(data.shape) < 0.02] = 100
    data[10:25, 20:35] = 100  # a large block: its inside cells spread nothing
    data[rng.random(data.shape) < 0.1] = -1
    codes, _ = value_codes(data)
    table = cost_table(INFLATED)
    inflated = inflate_codes(codes, table, inflation_profile(INFLATED, RES))
    assert np.array_equal(inflated, brute_force(codes, INFLATED))
    blocked = table[codes] < 0
    assert np.array_equal(inflated[blocked], codes[blocked])  # impassable cells unchanged
    assert np.all(table[inflated][~blocked] >= table[codes][~blocked])  # never cheaper
    assert np.all(table[inflated][~blocked] < INFLATED.lethal_cost)  # never lethal
    # Unknown cells next to obstacles are known at the inflation cost when that is higher.
    unknown_near = (codes == UNKNOWN_CODE) & (inflated != UNKNOWN_CODE)
    assert np.all(inflated[unknown_near] > INFLATED.unknown_cost)


def test_inflated_paths_keep_off_an_obstacle_and_report_the_plain_energy() -> None:
    data = np.zeros((40, 60), dtype=np.int8)
    data[0:20, 25:30] = 100  # a block whose top row is right below the straight line (y = 2.05)
    grid = CostGrid(data, RES, 0.0, 0.0)
    start, goal = (0.55, 2.05), (5.55, 2.05)
    energy = EnergyConfig()
    plain = GroundPlanner(PlannerConfig(), energy).plan(grid, start, goal)
    inflated = GroundPlanner(INFLATED, energy).plan(grid, start, goal)
    assert plain.found and inflated.found

    def clearance(waypoints: np.ndarray) -> float:
        """Smallest distance (m) from points along the path to the block's cells."""
        s = np.linspace(0.0, 1.0, 200)
        points = np.concatenate([a + s[:, None] * (b - a) for a, b in itertools.pairwise(waypoints)])
        rows, cols = np.nonzero(data == 100)
        cells = np.stack([(cols + 0.5) * RES, (rows + 0.5) * RES], axis=1)
        return float(np.min(np.hypot(*(points[:, None, :] - cells[None, :, :]).transpose(2, 0, 1))))

    assert clearance(plain.waypoints) < 0.2
    assert clearance(inflated.waypoints) >= 0.3
    assert inflated.length_m > plain.length_m
    # The figures are the costmap's, not the inflation's: the same as measuring the path afresh.
    measured = path_metrics(grid, inflated.waypoints, energy, INFLATED)
    assert inflated.energy_j == pytest.approx(measured.energy_j)
    assert inflated.terrain_cost == pytest.approx(measured.terrain_cost) == 0.0


def test_a_gap_that_is_the_only_way_stays_open() -> None:
    data = np.zeros((30, 40), dtype=np.int8)
    data[:, 20] = 100
    data[14:17, 20] = 0  # a 0.3 m gap in a wall across the map
    grid = CostGrid(data, RES, 0.0, 0.0)
    result = GroundPlanner(INFLATED, EnergyConfig()).plan(grid, (0.55, 1.55), (3.55, 1.55))
    assert result.found
