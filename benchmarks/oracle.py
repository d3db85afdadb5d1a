"""The oracle of the missions bench: what a mission costs at best on the *true* world.

For each leg of a mission (start to the first goal, then goal to goal) the oracle asks whether a
ground route exists on the simulator's true heights and materials, judged by the capability
model (:mod:`m4bt.learning.capability`: the robot's footprint disc, steps, slopes, roughness,
cloth) and by the simulator's grip (a footprint over a material on which the simulator lets a
wheel slip fully, ``sim.rubble_slip_fraction`` 1.0 in the shipped ``stuck_on_rubble`` mission,
is no route: the wheels turn and the body stays), and what the cheapest way costs: the shortest
such route at the drive energy (``energy.drive_power_w / drive_speed_mps``, 150 J/m on any
traversable cell), or flying the hop as the simulator flies it and charges it
(:func:`m4bt.sim.robot.flight_profile`: the climb to the flight clearance above the highest true
ground under the line, the cruise and the descent, all at the flight power, plus both
transforms), whichever is less. Over flat ground that is the mode
selector's model (d * P_f / v_f + 2 * C_t plus the climb and the descent, 2,400 J for 1 m of
clearance at 0.5 m/s); over taller obstacles under the line the flight climbs higher and costs
more.

The capability labels are searched on the terrain's own grid (0.02 m), as they are: the oracle
answers whether the robot fits, not whether its perception can tell. [!] Pooled onto the 0.1 m
costmap grid (a coarse cell traversable only when every fine cell in it is), the oracle found
no ground route in generated worlds 13, 24 and 26, whose ways round the cloth are only a little
wider than the footprint needs; we drove 26, and our flights in 13 and 24 went uncounted as
unneeded. Pooled onto the elevation map's 0.04 m grid, a 0.65 m gap (0.12 m wider than the
robot, the issue's figure) was open or closed by where it lay on the grid.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from m4bt.config import M4Config, PlannerConfig
from m4bt.learning.capability import capability_labels, within
from m4bt.perception.steps import CapabilityLimits
from m4bt.planning.astar import GroundPlanner
from m4bt.sim.robot import flight_profile, slip_fractions
from m4bt.sim.world import World
from m4bt.types import CostGrid


@dataclass(frozen=True)
class OracleLeg:
    """One leg of a mission on the true world; energies in joules, the ground route's length in
    metres (both inf when no route)."""

    start_xy: tuple[float, float]
    goal_xy: tuple[float, float]
    ground_j: float
    aerial_j: float
    ground_m: float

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
    """The capability labels of the true world on the terrain's grid, less the cells whose footprint
    disc reaches a material without grip: 0 traversable, 100 not."""
    limits = CapabilityLimits.of(
        config.traversability.capability, config.robot.track_width_m, config.robot.ground_clearance_m
    )
    terrain = world.terrain
    no_grip = slip_fractions(config.sim)[terrain.material] >= 1.0
    traversable = capability_labels(terrain, limits).traversable & ~within(
        no_grip, limits.footprint_radius_m, terrain.resolution_m
    )
    data = np.where(traversable, 0, 100).astype(np.int8)
    return CostGrid(data, terrain.resolution_m, terrain.origin_x_m, terrain.origin_y_m)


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
        ground_m = plan.length_m if plan.found else math.inf
        aerial_j = true_flight_energy_j(world, config, start_xy, goal_xy)
        legs.append(OracleLeg(start_xy, goal_xy, ground_j, aerial_j, ground_m))
        start_xy = goal_xy
    return legs


def true_flight_energy_j(
    world: World, config: M4Config, start_xy: tuple[float, float], goal_xy: tuple[float, float]
) -> float:
    """Energy (J) of flying the hop in the simulator: both transforms, climb, cruise and descent
    from and to the true ground height at the two points."""
    start_z, goal_z = (float(world.terrain.height_at(x, y)) for x, y in (start_xy, goal_xy))
    profile = flight_profile(world, (*start_xy, start_z), (*goal_xy, goal_z), config)
    return profile.energy_j(config.energy) + 2.0 * config.energy.transform_energy_j
