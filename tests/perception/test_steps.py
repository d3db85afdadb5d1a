"""The step rule where the traversability model gives no T (``m4bt.perception.steps``)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch

from m4bt.config import M4Config, PerceptionConfig
from m4bt.perception.pipeline import PerceptionPipeline
from m4bt.perception.steps import CapabilityLimits, judge_steps_where_unjudged
from m4bt.sim.lidar import Mid360
from m4bt.sim.terrain import Box, Terrain
from m4bt.types import Pose2D

RESOLUTION_M = 0.04
LIMITS = CapabilityLimits.of(
    M4Config().traversability.capability, M4Config().robot.track_width_m, M4Config().robot.ground_clearance_m
)
"""The shipped limits: a 0.075 m step, the 0.285 m label disc."""
RADIUS_M = LIMITS.footprint_radius_m


def wall_map() -> tuple[torch.Tensor, torch.Tensor]:
    """60 x 60 cells: floor in rows 0-29, a 0.2 m wall in rows 30-39, unseen rows 40 on."""
    elevation = torch.zeros((60, 60))
    elevation[30:40] = 0.2
    valid = torch.zeros((60, 60), dtype=torch.bool)
    valid[:40] = True
    return elevation, valid


def test_unjudged_cells_within_the_label_disc_of_a_step_become_untraversable() -> None:
    elevation, valid = wall_map()
    traversability = torch.full((60, 60), math.nan)
    traversability[:20] = 0.9  # the model judged the floor far from the wall
    judged, count = judge_steps_where_unjudged(traversability, elevation, valid, RESOLUTION_M, LIMITS)
    reach = math.floor(RADIUS_M / RESOLUTION_M)  # 7 cells
    # The step cells are rows 29 and 30 (their 3 x 3 blocks span floor and wall).
    assert (judged[29 - reach : 31 + reach][valid[29 - reach : 31 + reach]] == 0.0).all()
    assert count == int(valid[29 - reach : 31 + reach].sum())
    assert torch.isnan(judged[31 + reach : 40]).all(), "the wall's inside, beyond the disc, stays unjudged"
    assert torch.isnan(judged[20 : 29 - reach]).all(), "floor beyond the disc stays unjudged"
    assert torch.isnan(judged[40:]).all(), "unseen cells are never judged"
    assert (judged[:20] == 0.9).all(), "the model's values are kept"


def test_a_ramp_below_the_step_limit_and_cells_outside_wanted_are_left_alone() -> None:
    ramp = torch.arange(60, dtype=torch.float32)[:, None].expand(60, 60) * 0.03  # 1.5 cm per cell
    valid = torch.ones((60, 60), dtype=torch.bool)
    nothing = torch.full((60, 60), math.nan)
    judged, count = judge_steps_where_unjudged(nothing, ramp, valid, RESOLUTION_M, LIMITS)
    assert count == 0 and judged is nothing
    elevation, valid = wall_map()
    wanted = torch.zeros((60, 60), dtype=torch.bool)
    wanted[:, :10] = True
    judged, count = judge_steps_where_unjudged(nothing, elevation, valid, RESOLUTION_M, LIMITS, wanted)
    assert count > 0 and torch.isnan(judged[:, 10:]).all() and (judged[30, :10] == 0.0).all()


def test_a_non_finite_known_height_is_no_step() -> None:
    elevation = torch.zeros((30, 30))
    elevation[15, 15] = math.inf
    valid = torch.ones((30, 30), dtype=torch.bool)
    nothing = torch.full((30, 30), math.nan)
    _, count = judge_steps_where_unjudged(nothing, elevation, valid, RESOLUTION_M, LIMITS)
    assert count == 0


def test_a_wall_at_the_worlds_edge_is_lethal_in_the_costmap_where_the_cnn_gives_nothing() -> None:
    """The shipped CNN, the simulated MID-360 and a 0.2 m wall at the world's edge, nothing behind
    it: the network cannot judge the wall's cells (their patches reach past the edge), the rule
    makes them lethal; without it they stay unknown."""
    terrain = Terrain.flat(4.0, 8.0, 0.02, origin_x_m=-2.4, origin_y_m=-4.0).apply(
        [Box(x=1.45, y=0.0, length_m=0.3, width_m=8.0, height_m=0.2)]
    )
    results = {}
    for rule in (True, False):
        config = M4Config()
        config = dataclasses.replace(
            config,
            perception=dataclasses.replace(PerceptionConfig(), step_rule_where_unjudged=rule),
            costmap=dataclasses.replace(config.costmap, warmup_updates=0),
        )
        lidar = Mid360(config.sim, config.robot, seed=0)
        pipeline = PerceptionPipeline(config, device="cpu")
        for scan in range(12):
            pipeline.update(lidar.scan(terrain, Pose2D(0.02 * scan, 0.0, 0.0), 0.1 * scan))
        layers = pipeline.layers()
        assert layers is not None
        results[rule] = (pipeline, layers, pipeline.costmap())
    on, layers_on, grid_on = results[True]
    _, layers_off, grid_off = results[False]
    row, col = on.elevation_map.world_to_cell(1.58, 0.0)  # the wall's last cell before the edge
    assert layers_on.valid[row, col] and layers_on.elevation_m[row, col] > 0.15
    assert math.isnan(layers_off.traversability[row, col]), "the CNN cannot judge the wall's far cells"
    assert layers_on.traversability[row, col] == 0.0
    assert on.last_step_cells > 0
    judged_off = ~np.isnan(layers_off.traversability)
    assert np.array_equal(layers_on.traversability[judged_off], layers_off.traversability[judged_off])
    # The costmap cell that holds the wall's last fine cells: an obstacle, not unknown ground.
    assert grid_on.data[grid_on.world_to_cell(1.62, 0.0)] == M4Config().costmap.max_cost
    assert grid_off.data[grid_off.world_to_cell(1.62, 0.0)] == M4Config().costmap.initial_cost
