"""The energy and cost model shared by the planner, the mode selector and the simulator.

Ground (``docs/planning.md`` has the derivation). Driving one metre over a cell of costmap
value C (0..100, T = C / 100) takes

    e(C) = (P_d / v_d) * (1 + w_t * T)      joules per metre,

that is 150 J/m on free floor with the thesis's P_d = 45 W and v_d = 0.3 m/s, and w_t times
that figure more on the worst ground. The thesis's edge cost d * (1 + w_t * T + C_d) added
metres to joules per metre; here the terrain term scales the drive energy instead, so the
planner's objective *is* the ground energy in joules.

The energy of a path is the line integral of e over the path, with the costmap read as a
piecewise-constant field (one value per cell). For an A* step between the centres of two
neighbouring cells this is ``step_m * (e(C_a) + e(C_b)) / 2`` exactly.

Terrain cost (the thesis's table): the line integral of T over the path divided by the cell
size, i.e. the sum of T over the cells crossed, each weighted by the cell lengths travelled in
it. A path that crosses 2 m of a cloth of cost 80 on a 0.1 m map scores 16.

Aerial: a direct hop of d metres costs d * P_f / v_f + 2 * C_t (400 J/m plus one takeoff
and one landing of 300 J each).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from m4bt.config import EnergyConfig, PlannerConfig
from m4bt.planning import raster
from m4bt.planning.raster import UNKNOWN_CODE
from m4bt.types import CostGrid

COST_MAX = 100
"""Highest costmap value (OccupancyGrid semantics): T = C / COST_MAX."""


def drive_energy_per_m(energy: EnergyConfig) -> float:
    """C_d = P_d / v_d: ground energy per metre on free floor (J/m)."""
    return energy.drive_power_w / energy.drive_speed_mps


def ground_energy_per_m(cost: float | npt.NDArray[np.float64], energy: EnergyConfig) -> npt.ArrayLike:
    """e(C) = C_d * (1 + w_t * C / 100): ground energy per metre (J/m) over cost ``cost`` (0..100)."""
    return drive_energy_per_m(energy) * (1.0 + energy.terrain_weight * np.asarray(cost) / COST_MAX)


def aerial_energy_j(
    distance_m: float, energy: EnergyConfig, climb_m: float = 0.0, vertical_speed_mps: float = 1.0
) -> float:
    """Energy (J) of a direct flight of ``distance_m``: d * P_f / v_f + 2 * C_t, plus the climb of
    ``climb_m`` and the same descent at ``vertical_speed_mps``, 2 * h * P_f / v_z (0 by default:
    the thesis's model)."""
    cruise_j = distance_m * energy.flight_power_w / energy.flight_speed_mps
    vertical_j = 2.0 * climb_m * energy.flight_power_w / vertical_speed_mps
    return cruise_j + vertical_j + 2.0 * energy.transform_energy_j


def cost_table(planner: PlannerConfig) -> npt.NDArray[np.float64]:
    """The 256-entry table from a cell's int8 value (viewed as uint8) to its effective cost.

    0..lethal_cost-1 map to themselves; lethal values map to -1 (never entered); -1
    (unknown) maps to ``unknown_cost`` or to -1 under the 'lethal' policy; every other value
    (below -1 or above 100) is invalid and maps to -1. The configuration guarantees the policy and
    ``0 <= unknown_cost < lethal_cost <= 100`` (``m4bt.config``).
    """
    table = np.full(256, -1.0)
    table[: planner.lethal_cost] = np.arange(planner.lethal_cost, dtype=np.float64)
    if planner.unknown_policy == "cost":
        table[raster.UNKNOWN_CODE] = float(planner.unknown_cost)
    return table


INVALID_CODE = 127
"""Code given to cells whose value is not an OccupancyGrid value (NaN, out of range)."""


def cell_codes(grid: CostGrid) -> tuple[npt.NDArray[np.uint8], int]:
    """The grid's values as a C-contiguous uint8 array for the cost table, and the invalid-cell count.

    Raises ValueError for a grid that is not a non-empty 2-D numeric array with a positive,
    finite resolution and a finite origin. See :func:`value_codes` for the conversion.
    """
    data = np.asarray(grid.data)
    if data.ndim != 2 or data.shape[0] == 0 or data.shape[1] == 0:
        raise ValueError(f"costmap data must be a non-empty 2-D array, found shape {data.shape}")
    if not (math.isfinite(grid.resolution_m) and grid.resolution_m > 0):
        raise ValueError(f"costmap resolution_m must be positive and finite, found {grid.resolution_m}")
    if not (math.isfinite(grid.origin_x_m) and math.isfinite(grid.origin_y_m)):
        raise ValueError(f"costmap origin must be finite, found ({grid.origin_x_m}, {grid.origin_y_m})")
    return value_codes(data)


def value_codes(data: npt.NDArray[np.generic]) -> tuple[npt.NDArray[np.uint8], int]:
    """Costmap values as C-contiguous uint8 codes for the cost table, and the invalid-value count.

    int8 values are viewed without a copy (-1 becomes 255; values outside -1..100 stay
    invalid codes). Any other numeric array is converted: values that are not integers in
    -1..100 (NaN, infinities, 101, -5, 2.5) become INVALID_CODE, which the cost table treats
    as impassable. Raises ValueError for a non-numeric array.
    """
    if data.dtype == np.int8:
        codes = np.ascontiguousarray(data).view(np.uint8)
        return codes, int(_invalid_count(codes.reshape(-1)))
    if not np.issubdtype(data.dtype, np.number):
        raise ValueError(f"costmap data must be numeric, found dtype {data.dtype}")
    values = data.astype(np.float64)
    valid = np.isfinite(values) & (values >= -1) & (values <= COST_MAX) & (values == np.round(values))
    codes = np.where(valid, np.nan_to_num(values), INVALID_CODE).astype(np.int8).view(np.uint8)
    return np.ascontiguousarray(codes), int(np.count_nonzero(~valid))


@numba.njit(cache=True, nogil=True)
def _invalid_count(codes: npt.NDArray[np.uint8]) -> int:
    """Codes that are neither a cost (0..100) nor unknown (255, the int8 -1), in one pass over the
    map (numpy's two comparisons and count take four, with a temporary of the map's size each)."""
    count = 0
    for k in range(codes.shape[0]):
        code = codes[k]
        count += (code > COST_MAX) & (code != UNKNOWN_CODE)
    return count


@dataclass(frozen=True)
class PathMetrics:
    """Figures of a path on a costmap; see the module docstring for the definitions."""

    length_m: float
    terrain_cost: float
    """Line integral of T = C / 100 divided by the cell size (cell-lengths of full cost)."""
    energy_j: float
    max_cost: int
    """Highest effective cost (0..100) of any cell the path touches."""
    blocked: bool
    """True when the path touches an impassable cell (lethal, invalid, or unknown as lethal)."""


def metrics_from_integrals(
    length_cells: float,
    cost_cells: float,
    max_cost: float,
    blocked: bool,
    resolution_m: float,
    energy: EnergyConfig,
) -> PathMetrics:
    """Turn the cell-unit integrals of :mod:`m4bt.planning.raster` into :class:`PathMetrics`."""
    length_m = length_cells * resolution_m
    cost_m = cost_cells * resolution_m
    c_d = drive_energy_per_m(energy)
    return PathMetrics(
        length_m=length_m,
        terrain_cost=cost_cells / COST_MAX,
        energy_j=c_d * length_m + c_d * energy.terrain_weight * cost_m / COST_MAX,
        max_cost=round(max_cost),
        blocked=blocked,
    )


def world_to_cell_units(grid: CostGrid, points_xy: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """World (x, y) points (K, 2) in metres -> continuous (u, v) cell coordinates (column, row)."""
    origin = np.array([grid.origin_x_m, grid.origin_y_m])
    return np.ascontiguousarray((np.asarray(points_xy, dtype=np.float64) - origin) / grid.resolution_m)


def checked_waypoints(waypoints_xy: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """``waypoints_xy`` as a float64 (K, 2) array; ValueError unless non-empty and finite."""
    points = np.asarray(waypoints_xy, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2 or points.shape[0] == 0:
        raise ValueError(f"waypoints must be a non-empty (K, 2) array, found shape {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError("waypoints must be finite")
    return points


def path_metrics(
    grid: CostGrid,
    waypoints_xy: npt.NDArray[np.float64],
    energy: EnergyConfig,
    planner: PlannerConfig | None = None,
) -> PathMetrics:
    """Length, terrain cost, energy and max cost of the polyline ``waypoints_xy`` (K, 2) on ``grid``.

    ``planner`` gives the lethal threshold and the unknown policy (defaults when None).
    Cells outside the grid count as unknown. Raises ValueError for points that are not a
    non-empty (K, 2) array of finite numbers.
    """
    points = checked_waypoints(waypoints_xy)
    codes, _ = cell_codes(grid)
    table = cost_table(planner or PlannerConfig())
    integrals = raster.polyline_integral(codes, table, world_to_cell_units(grid, points))
    return metrics_from_integrals(*integrals, resolution_m=grid.resolution_m, energy=energy)
