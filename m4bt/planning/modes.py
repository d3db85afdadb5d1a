"""Ground-versus-aerial mode selection (thesis, Multimodal decision).

Both costs are energies in joules (``m4bt.planning.energy``): the ground cost is the drive
energy of the planned ground path, C_d * (1 + w_e * C / 100) per metre with
``ModeConfig.terrain_energy_weight`` w_e (the planner's own objective weighs terrain by w_t, a
preference rather than an energy; None compares that objective, the thesis's rule), the aerial
cost that of the direct hop, d * P_f / v_f + 2 * C_t, plus the climb to the flight clearance and
the descent at the flight power (``ModeConfig.count_climb``; without it, the thesis's model).
With hysteresis gamma: in ground mode, go aerial when aerial < ground; in aerial mode, go back
to ground only when ground < gamma * aerial. The impassable check fires when the highest cost
along the path exceeds ``ModeConfig.impassable_cost`` (optionally read on the costmap past the
path's first metres, see :meth:`ModeSelector.impassable`). The tree's AerialCheaper and
Impassable conditions call this service. With ``ModeConfig.unknown_ground_cost`` >= 0 the
ground side counts unseen cells at that cost (:meth:`ModeSelector.ground_energy_j`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt

from m4bt.config import EnergyConfig, FlightConfig, ModeConfig, PlannerConfig
from m4bt.planning import energy as energy_model
from m4bt.planning import geometry
from m4bt.types import CostGrid, Mode, PlanResult


class ModeSelector:
    """Compares ground and aerial energy with hysteresis; flags impassable paths."""

    def __init__(self, modes: ModeConfig, energy: EnergyConfig, flight: FlightConfig | None = None) -> None:
        self._modes = modes
        self._energy = energy
        self._flight = flight if flight is not None else FlightConfig()

    def aerial_energy_j(self, start_xy: tuple[float, float], goal_xy: tuple[float, float]) -> float:
        """Energy (J) of flying straight from ``start_xy`` to ``goal_xy`` (one takeoff, one landing;
        with ``modes.count_climb``, the climb to ``flight.clearance_m`` and the descent)."""
        climb_m = self._flight.clearance_m if self._modes.count_climb else 0.0
        return energy_model.aerial_energy_j(
            math.dist(start_xy, goal_xy), self._energy, climb_m, self._flight.vertical_speed_mps
        )

    def prefer_aerial(self, mode: Mode, ground_energy_j: float, aerial_energy_j: float) -> bool:
        """True when the robot, now in ``mode``, should be (or stay) aerial.

        A ground energy of +inf (no ground path) prefers aerial. A NaN on either side
        cannot be compared: the robot stays in its mode.
        """
        if math.isnan(ground_energy_j) or math.isnan(aerial_energy_j):
            return mode is Mode.AERIAL
        if mode is Mode.GROUND:
            return aerial_energy_j < ground_energy_j
        return not ground_energy_j < self._modes.hysteresis_gamma * aerial_energy_j

    def ground_energy_j(self, plan: PlanResult, grid: CostGrid | None = None) -> float:
        """The ground energy (J) that the decision compares with flight; +inf for a plan without a path.

        The path's drive energy with ``modes.terrain_energy_weight`` (None: the plan's own
        objective). With the costmap it was planned on and ``modes.unknown_ground_cost`` >= 0,
        the path is measured again on it with unseen cells at that cost; otherwise the terrain
        share of the plan's objective is rescaled from w_t to w_e.
        """
        if not plan.found:
            return math.inf
        weight = self._modes.terrain_energy_weight
        unknown_cost = self._modes.unknown_ground_cost
        if grid is not None and unknown_cost >= 0 and len(plan.waypoints) >= 2:
            judge = PlannerConfig(lethal_cost=100, unknown_cost=unknown_cost)
            energy = (
                self._energy if weight is None else dataclasses.replace(self._energy, terrain_weight=weight)
            )
            return energy_model.path_metrics(grid, plan.waypoints, energy, judge).energy_j
        if weight is None:
            return plan.energy_j
        flat_j = energy_model.drive_energy_per_m(self._energy) * plan.length_m
        planner_weight = self._energy.terrain_weight
        terrain_j = (plan.energy_j - flat_j) * weight / planner_weight if planner_weight > 0 else 0.0
        return flat_j + terrain_j

    def impassable(self, plan: PlanResult, grid: CostGrid | None = None, skip_m: float = 0.0) -> bool:
        """True when ``plan`` found a path whose highest cell cost exceeds ``impassable_cost``.

        With ``grid``, the cost is read on it along the path's waypoints (every half cell),
        leaving out the first ``skip_m`` metres and unknown cells; without, the plan's own
        ``max_cost`` (the whole path) is judged.
        """
        if not plan.found:
            return False
        if grid is None:
            return plan.max_cost > self._modes.impassable_cost
        return _known_max_cost(plan.waypoints, grid, skip_m) > self._modes.impassable_cost


def _known_max_cost(waypoints: npt.NDArray[np.float64], grid: CostGrid, skip_m: float) -> int:
    """Highest known cost (0..100) on ``grid`` along the polyline past its first ``skip_m`` metres
    (-1 when no known cell lies there; cells off the grid are unknown)."""
    points = np.asarray(waypoints, dtype=np.float64).reshape(-1, 2)
    if len(points) < 2:
        return -1
    arcs = geometry.arc_lengths(points)
    s = np.arange(skip_m, arcs[-1] + 1e-9, grid.resolution_m / 2.0)
    if len(s) == 0:
        return -1
    x, y = np.interp(s, arcs, points[:, 0]), np.interp(s, arcs, points[:, 1])
    rows = np.floor((y - grid.origin_y_m) / grid.resolution_m).astype(np.int64)
    cols = np.floor((x - grid.origin_x_m) / grid.resolution_m).astype(np.int64)
    inside = (rows >= 0) & (rows < grid.shape[0]) & (cols >= 0) & (cols < grid.shape[1])
    values = np.asarray(grid.data)[rows[inside], cols[inside]].astype(np.int64)
    known = values[(values >= 0) & (values <= 100)]
    return int(known.max()) if known.size else -1
