"""Replanning policy: keep the current path unless a new plan is clearly better.

The ComputeGroundPath leaf plans at ``PlannerConfig.replan_rate_hz``. Costs change a little
with every costmap update, and two routes of almost equal energy would make the path flap
between them. :class:`PathKeeper` keeps the current path while it is still valid and not worse
than the new one by more than ``PlannerConfig.replan_hysteresis``, or by more than
``replan_reversal_hysteresis`` when the new path would turn the robot round (it leaves in a
direction more than 90 degrees from the kept one's). Once a path has turned the robot round,
no other turn round is taken until the robot has moved ``replan_reversal_commit_m`` from where
it turned, unless the path it follows is blocked.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from m4bt.config import EnergyConfig, PlannerConfig
from m4bt.planning import geometry
from m4bt.planning.energy import PathMetrics, path_metrics
from m4bt.types import CostGrid, PlanResult, ReasonCode


class PathKeeper:
    """Chooses between the path being followed and a freshly planned one.

    ``choose`` returns ``new`` when there is no current path, when the current one is blocked
    on ``grid``, leads elsewhere, or the robot has left it by more than
    ``replan_max_deviation_m``, or when ``new`` is cheaper than the rest of the current path
    by more than the hysteresis fraction (the reversal one when the two leave the robot in
    directions more than 90 degrees apart). Otherwise it returns the rest of the current path
    from the robot on, measured on ``grid``. When ``new`` failed (NO_PATH, TIMEOUT, ...), a
    current path that is still valid is kept. After a turn round (for a cheaper path or because
    the kept path was blocked), a new path that would turn the robot round again is refused
    while the robot is within ``replan_reversal_commit_m`` of where it turned and its own path
    is not blocked.
    """

    def __init__(self, planner: PlannerConfig, energy: EnergyConfig) -> None:
        self._planner = planner
        self._energy = energy
        self._turned_round_at: npt.NDArray[np.float64] | None = None

    def choose(self, current: PlanResult | None, new: PlanResult, grid: CostGrid) -> PlanResult:
        """The plan to follow from now on (see the class docstring)."""
        if current is None or not current.found or len(current.waypoints) == 0:
            self._turned_round_at = None
            return new
        if not new.found:
            metrics = path_metrics(grid, current.waypoints, self._energy, self._planner)
            return new if metrics.blocked else _kept(current.waypoints, current.cells, metrics, new)
        if math.dist(current.waypoints[-1], new.waypoints[-1]) > grid.resolution_m:
            self._turned_round_at = None
            return new
        robot = new.waypoints[0]
        rest = self._rest_of(current.waypoints, robot, grid.resolution_m)
        if rest is None:
            self._turned_round_at = None
            return new
        metrics = path_metrics(grid, rest, self._energy, self._planner)
        reach_m = self._planner.replan_heading_distance_m
        turning_round = _direction(rest, reach_m) @ _direction(new.waypoints, reach_m) < 0.0
        hysteresis = (
            self._planner.replan_reversal_hysteresis if turning_round else self._planner.replan_hysteresis
        )
        committed = (
            turning_round
            and self._turned_round_at is not None
            and math.dist(robot, self._turned_round_at) < self._planner.replan_reversal_commit_m
        )
        if metrics.blocked or (not committed and metrics.energy_j > new.energy_j * (1.0 + hysteresis)):
            if turning_round:
                self._turned_round_at = np.array(robot, dtype=np.float64)
            return new
        cells = current.cells
        if len(cells) > 0:
            centres = (cells[:, ::-1] + 0.5) * grid.resolution_m + np.array(
                [grid.origin_x_m, grid.origin_y_m]
            )
            cells = cells[int(np.argmin(np.hypot(*(centres - robot).T))) :]
        return _kept(rest, cells, metrics, new)

    def _rest_of(
        self, waypoints: npt.NDArray[np.float64], robot: npt.NDArray[np.float64], cell_m: float
    ) -> npt.NDArray[np.float64] | None:
        """The current path from the robot on, or None when the robot is too far from it.

        The robot joins the path where the way on is shortest (the distance to the join plus the
        path's length after it), among the points of the path no more than two cells (``cell_m``)
        farther than its nearest one. [!] Joined at the nearest point, a robot that had cut a
        corner of its path (it drives arcs, and each plan starts at its cell's centre) was sent
        back to the part it had passed; each keep added such a step, the path came to start
        backwards, which read as a turn round that the reversal hysteresis kept, and the robot
        turned back and stood until Stuck fired (generated world 108 of the missions bench).
        """
        if len(waypoints) == 1:
            distance_m = math.dist(waypoints[0], robot)
            if distance_m > self._planner.replan_max_deviation_m:
                return None
            return np.array([robot] + ([waypoints[0]] if distance_m > 0.0 else []))
        joins, distance = geometry.segment_closest_points(waypoints, robot)
        nearest_m = float(distance.min())
        if nearest_m > self._planner.replan_max_deviation_m:
            return None
        arcs = geometry.arc_lengths(waypoints)
        after_m = np.hypot(*(waypoints[1:] - joins).T) + (arcs[-1] - arcs[1:])
        way_on_m = np.where(distance <= nearest_m + 2.0 * cell_m, distance + after_m, np.inf)
        segment = int(np.argmin(way_on_m))
        rest = [robot]
        if distance[segment] > 0.0:
            rest.append(joins[segment])
        rest.extend(p for p in waypoints[segment + 1 :] if math.dist(p, rest[-1]) > 0.0)
        return np.array(rest, dtype=np.float64)


def _direction(waypoints: npt.NDArray[np.float64], reach_m: float) -> npt.NDArray[np.float64]:
    """Unit vector from a path's start to its point ``reach_m`` along (zero for a path of no length)."""
    arcs = geometry.arc_lengths(waypoints)
    along = min(reach_m, float(arcs[-1]))
    point = np.array([np.interp(along, arcs, waypoints[:, 0]), np.interp(along, arcs, waypoints[:, 1])])
    offset = point - waypoints[0]
    norm = float(np.hypot(*offset))
    return offset / norm if norm > 0.0 else np.zeros(2)


def _kept(
    waypoints: npt.NDArray[np.float64], cells: npt.NDArray[np.int64], metrics: PathMetrics, new: PlanResult
) -> PlanResult:
    """The kept path as a found plan, with its figures measured on the latest grid."""
    return PlanResult(
        reason=ReasonCode.NONE,
        waypoints=waypoints,
        length_m=metrics.length_m,
        terrain_cost=metrics.terrain_cost,
        energy_j=metrics.energy_j,
        max_cost=metrics.max_cost,
        expansions=new.expansions,
        planning_time_s=new.planning_time_s,
        cells=cells,
        invalid_cells=new.invalid_cells,
    )
