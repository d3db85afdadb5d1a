"""Keep-outs: discs of the costmap that the ground planner must not enter.

The default tree's recoveries mark one where the local controller gave up (the map showed a way
that the footprint could not take), so that the replan looks for another route instead of
sending the robot back into the same passage; see ``AvoidBlockedPassage``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
import numpy.typing as npt

from m4bt.planning.energy import COST_MAX
from m4bt.planning.geometry import arc_lengths, arc_position_m
from m4bt.types import CostGrid


def with_keepouts(grid: CostGrid, discs: Iterable[tuple[float, float, float]]) -> CostGrid:
    """A copy of ``grid`` whose cells with centres inside any (x, y, radius) disc (metres) read
    lethal (100); ``grid`` itself when there are no discs or none touches it."""
    data: npt.NDArray[np.int8] | None = None
    res = grid.resolution_m
    for x_m, y_m, radius_m in discs:
        r0, c0 = grid.world_to_cell(x_m - radius_m, y_m - radius_m)
        r1, c1 = grid.world_to_cell(x_m + radius_m, y_m + radius_m)
        r0, c0 = max(r0, 0), max(c0, 0)
        r1, c1 = min(r1 + 1, grid.shape[0]), min(c1 + 1, grid.shape[1])
        if r0 >= r1 or c0 >= c1:
            continue
        centre_x = grid.origin_x_m + (np.arange(c0, c1) + 0.5) * res
        centre_y = grid.origin_y_m + (np.arange(r0, r1) + 0.5) * res
        inside = np.hypot(centre_x[None, :] - x_m, centre_y[:, None] - y_m) <= radius_m
        if not inside.any():
            continue
        if data is None:
            data = np.array(grid.data, dtype=np.int8, copy=True)
        data[r0:r1, c0:c1][inside] = COST_MAX
    if data is None:
        return grid
    return CostGrid(data, res, grid.origin_x_m, grid.origin_y_m)


def point_ahead(
    path_xy: npt.NDArray[np.float64], x_m: float, y_m: float, ahead_m: float
) -> tuple[float, float]:
    """The point of the polyline ``path_xy`` (K, 2) ``ahead_m`` metres past the point nearest to
    (x_m, y_m), or its end when it is shorter."""
    points = np.asarray(path_xy, dtype=np.float64)
    if len(points) < 2:
        return float(points[-1, 0]), float(points[-1, 1])
    arcs = arc_lengths(points)
    along = min(arc_position_m(points, np.array([x_m, y_m])) + ahead_m, float(arcs[-1]))
    x, y = np.interp(along, arcs, points[:, 0]), np.interp(along, arcs, points[:, 1])
    if not (math.isfinite(x) and math.isfinite(y)):
        return float(points[-1, 0]), float(points[-1, 1])
    return float(x), float(y)
