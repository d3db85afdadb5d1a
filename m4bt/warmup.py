"""Compile (or load from numba's cache) every kernel a mission runs, before its clock starts.

numba compiles a kernel on its first call: 4 to 20 s on a fresh install, with an empty cache.
Inside a mission that first call would be the first plan, whose search budget
(``planner.timeout_s``, 1 s) the compile overruns: the plan ends TIMEOUT and feeds the no-path
detector. :func:`warm_up_kernels` calls each kernel once, through the services' public functions,
on a tiny problem, so that the mission, its stage timings and the benchmarks see only compiled
code. With a warm cache it takes a fraction of a second.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from m4bt.clock import Clock, WallClock
from m4bt.config import M4Config
from m4bt.perception.elevation_map import ElevationMap
from m4bt.planning.astar import GroundPlanner
from m4bt.planning.controller import LocalController
from m4bt.types import CostGrid, Pose2D, Twist2D

_GRID_CELLS = 24
"""Side of the warm-up costmap, in cells: large enough for every kernel's code path to run."""
_WARMUP_INFLATION_M = 0.2
"""Inflation radius of the second warm-up plan, so that the inflation kernel compiles too (m)."""
_WARMUP_PLAN_BUDGET_S = 3600.0
"""Time budget of the warm-up plans: far beyond any compile time, so they never end TIMEOUT (the
configuration's numbers are finite, so "unlimited" is an hour)."""


def _warmup_grid(resolution_m: float) -> CostGrid:
    """A small costmap with a wall, an unknown patch and costs, crossed from left to right."""
    data = np.full((_GRID_CELLS, _GRID_CELLS), 10, dtype=np.int8)
    data[4:20, 11] = 100  # a wall to go around
    data[2:5, 15:18] = -1  # an unknown patch
    data[14:18, 3:6] = 60
    return CostGrid(data, resolution_m, 0.0, 0.0)


def warm_up_kernels(config: M4Config, clock: Clock | None = None) -> float:
    """Run every numba kernel of planning, control and map fusion once; returns the seconds taken.

    The plans get a budget they never reach here: their point is to compile, not to be quick.
    """
    clock = clock or WallClock()
    started_s = clock.now()
    resolution_m = 0.1
    grid = _warmup_grid(resolution_m)
    start_xy = (0.5 * resolution_m, 0.5 * resolution_m)
    goal_xy = ((_GRID_CELLS - 0.5) * resolution_m, (_GRID_CELLS - 0.5) * resolution_m)
    unlimited = dataclasses.replace(config.planner, timeout_s=_WARMUP_PLAN_BUDGET_S)
    planner = GroundPlanner(unlimited, config.energy)
    plan = planner.plan(grid, start_xy, goal_xy)
    planner.plan(grid, start_xy, goal_xy)  # again: a planner asked for the same goal keeps its search
    changed = grid.data.copy()
    changed[10, 5] = 40
    planner.plan(CostGrid(changed, resolution_m, 0.0, 0.0), start_xy, goal_xy)  # and repairs it
    inflated = dataclasses.replace(unlimited, inflation_radius_m=_WARMUP_INFLATION_M)
    GroundPlanner(inflated, config.energy).plan(grid, start_xy, goal_xy)
    if len(plan.waypoints) >= 2:
        controller = LocalController(config.controller, config.drive, config.planner)
        first, second = plan.waypoints[0], plan.waypoints[1]
        heading = math.atan2(float(second[1] - first[1]), float(second[0] - first[0]))
        controller.compute(
            Pose2D(float(first[0]), float(first[1]), heading), Twist2D(0.0, 0.0), plan.waypoints, grid, 0.0
        )
    elevation = ElevationMap(config.elevation_map, device=config.perception.device)
    if elevation.fusion_backend == "numba":
        rng = np.random.default_rng(0)
        points = np.column_stack(
            [rng.uniform(-1.0, 1.0, 256), rng.uniform(-1.0, 1.0, 256), rng.uniform(-0.5, 0.0, 256)]
        ).astype(np.float32)
        elevation.update(points, (0.0, 0.0, 0.3), Pose2D(0.0, 0.0, 0.0), 1.0)
    return clock.now() - started_s
