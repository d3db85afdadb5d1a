"""Obstacle inflation for the planner's search (after Nav2's inflation layer), compiled.

The A* of :mod:`m4bt.planning.astar` alone plans through the cheapest cells, and those are often
the ones right beside an obstacle: the robot then brushes it, or the local controller finds no
safe arc there. Inflation raises the cost of every passable cell near an impassable one, so
that paths run down the middle of a gap and keep off obstacle corners, while a gap that is the
only way stays open (an inflated cell is dear, never lethal).

A cell at distance d (m, centre to centre) from the nearest impassable cell gets at least

    C_infl(d) = floor(inflation_cost * exp(-inflation_decay_per_m * (d - resolution)))

for d <= ``inflation_radius_m``, and nothing beyond; ``inflation_cost`` is the cost of a cell
next to an obstacle and stays below ``lethal_cost``. A cell keeps its own cost when that is
higher; an unknown cell becomes known at C_infl when C_infl is above ``unknown_cost``.
Impassable cells themselves are unchanged.

Inflation steers the search only: the planner measures the path it finds (length, terrain cost,
energy) on the costmap as it is, so the energies that the mode selector compares with flight
are the terrain's, not the inflation's.

Only impassable cells with a passable 4-neighbour spread cost: the nearest impassable cell of
any passable cell is such a boundary cell, so the result is the same as stamping every one,
and the large lethal areas of a map (a geofence, the inside of a wall) cost nothing.
"""

from __future__ import annotations

import numba
import numpy as np
import numpy.typing as npt

from m4bt.config import PlannerConfig


def inflation_profile(planner: PlannerConfig, resolution_m: float) -> npt.NDArray[np.uint8]:
    """C_infl of each cell offset (2R + 1, 2R + 1) around an impassable cell; R = radius in cells.

    Empty (0 x 0) when inflation is off (radius below one cell or zero cost)."""
    radius_cells = int(planner.inflation_radius_m / resolution_m + 1e-9)
    if radius_cells < 1 or planner.inflation_cost == 0:
        return np.zeros((0, 0), dtype=np.uint8)
    offsets = np.arange(-radius_cells, radius_cells + 1)
    distance_m = np.hypot(offsets[:, None], offsets[None, :]) * resolution_m
    cost = np.floor(
        planner.inflation_cost * np.exp(-planner.inflation_decay_per_m * (distance_m - resolution_m)) + 1e-9
    )
    cost[(distance_m > planner.inflation_radius_m + 1e-9) | (distance_m == 0.0)] = 0
    return np.clip(cost, 0, planner.inflation_cost).astype(np.uint8)


@numba.njit(cache=True, nogil=True)
def _inflate(
    codes: npt.NDArray[np.uint8], table: npt.NDArray[np.float64], profile: npt.NDArray[np.uint8]
) -> npt.NDArray[np.uint8]:
    rows, cols = codes.shape
    radius = profile.shape[0] // 2
    out = codes.copy()
    for r in range(rows):
        for c in range(cols):
            if table[codes[r, c]] >= 0.0:
                continue
            boundary = (
                (r > 0 and table[codes[r - 1, c]] >= 0.0)
                or (r + 1 < rows and table[codes[r + 1, c]] >= 0.0)
                or (c > 0 and table[codes[r, c - 1]] >= 0.0)
                or (c + 1 < cols and table[codes[r, c + 1]] >= 0.0)
            )
            if not boundary:
                continue
            for dr in range(-radius, radius + 1):
                rr = r + dr
                if rr < 0 or rr >= rows:
                    continue
                for dc in range(-radius, radius + 1):
                    cc = c + dc
                    value = profile[dr + radius, dc + radius]
                    if value == 0 or cc < 0 or cc >= cols:
                        continue
                    current = table[out[rr, cc]]
                    if current >= 0.0 and value > current:
                        out[rr, cc] = value
    return out


def inflate_codes(
    codes: npt.NDArray[np.uint8], table: npt.NDArray[np.float64], profile: npt.NDArray[np.uint8]
) -> npt.NDArray[np.uint8]:
    """The cell codes (uint8 OccupancyGrid values, see :func:`m4bt.planning.energy.value_codes`)
    with the inflation ``profile`` spread from every impassable cell (``table`` < 0); ``codes``
    itself when the profile is empty."""
    if profile.size == 0:
        return codes
    return _inflate(np.ascontiguousarray(codes), table, profile)
