"""The mission area that plans stay in: ``planner.geofence_m`` and the world's extent.

Kept apart from :mod:`m4bt.planning.service`, which needs the search and its compiled kernels,
so that a mission's validation checks the fence without loading them.
"""

from __future__ import annotations

import numpy as np

from m4bt.config import ConfigError, M4Config
from m4bt.types import CostGrid

Bounds = tuple[float, float, float, float]
"""An axis-aligned area: (x_min, x_max, y_min, y_max) in metres, map frame."""


def mission_area(config: M4Config, world_m: Bounds | None = None) -> Bounds | None:
    """The area plans must stay in: ``planner.geofence_m`` narrowed to ``world_m`` (either may be
    absent; None when both are). Raises ConfigError for a fence that is not 4 ordered bounds."""
    fence = config.planner.geofence_m
    if fence and (len(fence) != 4 or not (fence[0] < fence[1] and fence[2] < fence[3])):
        raise ConfigError(
            f"'planner.geofence_m': expected (x_min, x_max, y_min, y_max) with x_min < x_max and "
            f"y_min < y_max, found {list(fence)}"
        )
    if not fence:
        return world_m
    x_min, x_max, y_min, y_max = fence
    if world_m is None:
        return (x_min, x_max, y_min, y_max)
    return (max(x_min, world_m[0]), min(x_max, world_m[1]), max(y_min, world_m[2]), min(y_max, world_m[3]))


def fenced(grid: CostGrid, area_m: Bounds, fence_cost: int) -> CostGrid:
    """``grid`` (a copy) with every cell whose centre lies outside ``area_m`` set to ``fence_cost``."""
    x_min, x_max, y_min, y_max = area_m
    rows, cols = grid.shape
    centre_x = grid.origin_x_m + (np.arange(cols) + 0.5) * grid.resolution_m
    centre_y = grid.origin_y_m + (np.arange(rows) + 0.5) * grid.resolution_m
    outside = ((centre_y < y_min) | (centre_y > y_max))[:, None] | ((centre_x < x_min) | (centre_x > x_max))[
        None, :
    ]
    data = grid.data.copy()
    data[outside] = fence_cost
    return CostGrid(data, grid.resolution_m, grid.origin_x_m, grid.origin_y_m)
