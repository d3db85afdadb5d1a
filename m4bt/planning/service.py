"""The ground planning service of every backend: A* in a geofence, path keeping, the goal as the end.

:class:`PlanningService` is the ``GroundPlannerService`` that :func:`m4bt.stack.build_services`
gives the leaves on every backend. Each request:

0. with ``planner.open_passages``, gives the search back the lethal cells in which the grid's
   fine detail shows the robot's centre fits (:mod:`~m4bt.planning.passages`);
1. fences the grid: every cell whose centre lies outside the mission area is made lethal
   (:mod:`~m4bt.planning.geofence`). The area is what the mission gives (``planner.geofence_m``,
   a box, narrowed to what the backend knows of the world, the simulator's world extent;
   ``planner.geofence_polygon_m``; ``planner.keepout_zones_m``, the areas to stay out of).
   Beyond the mapped ground the costmap stays unknown, and an optimistic planner would route
   round walls through the void;
2. with ``planner.footprint_search``, makes the grid the footprint search's
   (:class:`~m4bt.planning.footprint.FootprintSearch`);
3. plans afresh (:class:`~m4bt.planning.astar.GroundPlanner`), and lets
   :class:`~m4bt.planning.replanning.PathKeeper` keep the current path to the same goal unless
   the new one is clearly better or the current one is no longer valid;
4. ends a found path at the goal itself (:func:`ending_at`): the planner's waypoints end at the
   centre of the goal's cell, up to half a diagonal cell from the goal, while the controller stops
   within its goal tolerance of the path's end and GoalReached asks for that tolerance from the
   goal, so the robot could otherwise stop where the tree does not count the goal reached.

The result carries the grid the search ran on (``PlanResult.grid``) when steps 0-2 changed the
one given: the leaves judge the path's costs on it (Impassable, AerialCheaper), so that a cell the
search was given back is not called impassable by its max-pooled cost. Listeners
(:meth:`PlanningService.add_listener`) see every request's :class:`PlanAttempt` (without that
grid): the simulator records it for the report, the ROS backend publishes the chosen path.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from m4bt.clock import Clock
from m4bt.config import M4Config
from m4bt.planning.astar import GroundPlanner
from m4bt.planning.footprint import FootprintSearch
from m4bt.planning.geofence import Bounds, fenced, mission_area
from m4bt.planning.passages import open_passages
from m4bt.planning.replanning import PathKeeper
from m4bt.types import CostGrid, PlanResult


@dataclasses.dataclass(frozen=True)
class PlanAttempt:
    """One planning request: where from and to, what the search found, and what was chosen."""

    start_xy: tuple[float, float]
    goal_xy: tuple[float, float]
    fresh: PlanResult
    """The search's own result (its ``planning_time_s`` is the search's wall time)."""
    chosen: PlanResult
    """What the leaves got: ``fresh`` or the kept path, ending at the goal."""


def ending_at(plan: PlanResult, goal_xy: tuple[float, float]) -> PlanResult:
    """``plan`` with ``goal_xy`` appended to its waypoints when it is found and does not end there.

    The added segment lies inside the goal's cell; its length is added to ``length_m``, its few
    joules are not added to the plan's energy."""
    if not plan.found or len(plan.waypoints) == 0 or math.dist(plan.waypoints[-1], goal_xy) == 0.0:
        return plan
    waypoints = np.vstack([plan.waypoints, np.asarray(goal_xy, dtype=np.float64)])
    extra_m = math.dist(plan.waypoints[-1], goal_xy)
    return dataclasses.replace(plan, waypoints=waypoints, length_m=plan.length_m + extra_m)


class PlanningService:
    """The ground planner of every backend (see the module docstring).

    ``timer`` measures the search's time budget (default: the wall clock); ``area_m`` is the
    backend's knowledge of the world's extent (the simulator's), combined with the mission's
    fence settings (``planner.geofence_m``, ``geofence_polygon_m``, ``keepout_zones_m``) by
    :func:`mission_area` into ``area``. ``plan`` runs in the leaves' worker.
    """

    def __init__(self, config: M4Config, timer: Clock | None = None, area_m: Bounds | None = None) -> None:
        self.area = mission_area(config, area_m)
        self._fence_cost = config.planner.lethal_cost
        self._open_passages = config.planner.open_passages
        self._band_cost = config.controller.obstacle_band_cost
        self._fence_mask: tuple[tuple[int, int, float, float, float], npt.NDArray[np.bool_]] | None = None
        self._planner = GroundPlanner(config.planner, config.energy, clock=timer)
        self._keeper = PathKeeper(config.planner, config.energy)
        self._footprint_search = (
            FootprintSearch.from_config(config) if config.planner.footprint_search else None
        )
        self._listeners: list[Callable[[PlanAttempt], None]] = []
        self._current: PlanResult | None = None
        self._current_goal: tuple[float, float] | None = None

    def _fenced(self, grid: CostGrid) -> CostGrid:
        """``grid`` (a copy) with the cells outside the mission area lethal; the mask is kept while
        the grid's shape, resolution and origin stay the same (a polygon costs a pass per edge)."""
        assert self.area is not None
        key = (*grid.shape, grid.resolution_m, grid.origin_x_m, grid.origin_y_m)
        if self._fence_mask is None or self._fence_mask[0] != key:
            self._fence_mask = (key, self.area.fenced_cells(grid))
        return fenced(grid, self._fence_mask[1], self._fence_cost)

    def add_listener(self, listener: Callable[[PlanAttempt], None]) -> None:
        """Call ``listener`` with each request's :class:`PlanAttempt` (in the planning thread)."""
        self._listeners.append(listener)

    def plan(self, grid: CostGrid, start_xy: tuple[float, float], goal_xy: tuple[float, float]) -> PlanResult:
        given = grid
        if self._open_passages:
            grid = open_passages(grid, self._fence_cost, self._band_cost)
        if self.area is not None:
            grid = self._fenced(grid)
        if self._footprint_search is not None:
            grid = self._footprint_search.apply(grid, start_xy)
        fresh = self._planner.plan(grid, start_xy, goal_xy)
        current = self._current if goal_xy == self._current_goal else None
        chosen = ending_at(self._keeper.choose(current, fresh, grid), goal_xy)
        self._current, self._current_goal = (chosen, goal_xy) if chosen.found else (None, None)
        attempt = PlanAttempt(
            (float(start_xy[0]), float(start_xy[1])), (float(goal_xy[0]), float(goal_xy[1])), fresh, chosen
        )
        for listener in self._listeners:
            listener(attempt)
        return chosen if grid is given else dataclasses.replace(chosen, grid=grid)
