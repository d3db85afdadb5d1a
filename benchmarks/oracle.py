"""The oracle of the missions bench: what a mission costs at best on the *true* world.

For each leg of a mission (start to the first goal, then goal to goal) the oracle asks whether a
ground route exists on the simulator's true heights and materials, judged by the capability
model (:mod:`m4bt.learning.capability`: the robot's footprint disc, steps, slopes, roughness,
cloth), and what the cheapest way costs: the shortest such route at the drive energy
(``energy.drive_power_w / drive_speed_mps``, 150 J/m on any traversable cell), or flying the hop
(``m4bt.planning.energy.aerial_energy_j``, both transforms included), whichever is less.

The capability labels are pooled onto the costmap's grid (``costmap.resolution_m``): a coarse
cell is traversable only when every fine cell in it is, so a route the oracle finds is one the
robot's perception could in principle find too.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from m4bt.config import M4Config, PlannerConfig
from m4bt.learning.capability import CapabilityLimits, capability_labels
from m4bt.planning.astar import GroundPlanner
from m4bt.planning.energy import aerial_energy_j
from m4bt.sim.world import World
from m4bt.types import CostGrid


@dataclass(frozen=True)
class OracleLeg:
    """One leg of a mission on the true world; energies in joules (ground: inf when no route)."""

    start_xy: tuple[float, float]
    goal_xy: tuple[float, float]
    ground_j: float
    aerial_j: float

    @property
    def ground_route(self) -> bool:
        return math.isfinite(self.ground_j)

    @property
    def ground_cheaper(self) -> bool:
        return self.ground_j < self.aerial_j

    @property
    def best_j(self) -> float:
        return min(self.ground_j, self.aerial_j)


def true_costmap(world: World, config: M4Config) -> CostGrid:
    """The capability labels of the true world on the costmap's grid: 0 traversable, 100 not."""
    limits = CapabilityLimits.of(
        config.traversability.capability, config.robot.track_width_m, config.robot.ground_clearance_m
    )
    traversable = capability_labels(world.terrain, limits).traversable
    terrain = world.terrain
    factor = max(1, round(config.costmap.resolution_m / terrain.resolution_m))
    rows, cols = (traversable.shape[0] // factor, traversable.shape[1] // factor)
    blocks = traversable[: rows * factor, : cols * factor].reshape(rows, factor, cols, factor)
    data = np.where(blocks.all(axis=(1, 3)), 0, 100).astype(np.int8)
    return CostGrid(data, terrain.resolution_m * factor, terrain.origin_x_m, terrain.origin_y_m)


def oracle_legs(
    world: World, config: M4Config, start_xy: tuple[float, float], goals: tuple[tuple[float, float], ...]
) -> list[OracleLeg]:
    """The oracle's verdict on every leg of a mission from ``start_xy`` through ``goals``."""
    grid = true_costmap(world, config)
    planner_config = dataclasses.replace(
        PlannerConfig(), lethal_cost=100, unknown_cost=0, timeout_s=120.0, inflation_radius_m=0.0
    )
    planner = GroundPlanner(planner_config, config.energy)
    legs = []
    for goal_xy in goals:
        plan = planner.plan(grid, start_xy, goal_xy)
        ground_j = plan.energy_j if plan.found else math.inf
        legs.append(
            OracleLeg(
                start_xy, goal_xy, ground_j, aerial_energy_j(math.dist(start_xy, goal_xy), config.energy)
            )
        )
        start_xy = goal_xy
    return legs
