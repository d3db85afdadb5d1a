"""The costmap's T corrected to the traversability model's training prior
(``perception.prior_correction``, ``m4bt.perception.traversability.corrected_for_prior``)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from m4bt.config import M4Config, PerceptionConfig
from m4bt.perception.costmap import traversability_to_cost
from m4bt.perception.pipeline import PerceptionPipeline
from m4bt.perception.traversability import (
    TraversabilityEstimator,
    TraversabilityNet,
    corrected_for_prior,
    save_weights,
)
from m4bt.sim.lidar import Mid360
from m4bt.sim.terrain import Box, Terrain
from m4bt.types import Pose2D


def test_the_correction_multiplies_the_odds_by_the_priors_odds() -> None:
    t = torch.tensor([0.0, 0.2, 0.5, 0.9, 1.0, math.nan])
    corrected = corrected_for_prior(t, 0.8)
    odds = corrected[1:4] / (1.0 - corrected[1:4])
    assert torch.allclose(odds, t[1:4] / (1.0 - t[1:4]) * 4.0)
    assert corrected[0] == 0.0 and corrected[4] == 1.0 and torch.isnan(corrected[5])
    assert corrected[2] == pytest.approx(0.8)  # an even verdict becomes the prior
    assert torch.equal(corrected_for_prior(t[:5], 0.5), t[:5])  # a 50 % prior changes nothing
    with pytest.raises(ValueError, match=r"\(0, 1\)"):
        corrected_for_prior(t, 1.0)


def test_the_shipped_weights_carry_their_training_prior_and_bare_weights_none(tmp_path: Path) -> None:
    config = M4Config().traversability
    shipped = TraversabilityEstimator(config, "cpu")
    stored = shipped.weights_info["held_out_metrics"]["train_cells_positive_fraction"]
    assert shipped.traversable_prior == stored and 0.8 < stored < 0.9
    bare = tmp_path / "bare.pt"
    save_weights(TraversabilityNet(config), config, bare, {})
    assert TraversabilityEstimator(config, "cpu", weights=bare).traversable_prior is None


class EvenVerdict:
    """Test-only model: T = 0.5 at every known cell, trained (it says) where 80 % was traversable."""

    traversable_prior = 0.8

    def __init__(self) -> None:
        self.device = torch.device("cpu")

    def infer(
        self,
        elevation: torch.Tensor,
        valid: torch.Tensor,
        changed: torch.Tensor | None = None,
        previous: torch.Tensor | None = None,
        wanted: torch.Tensor | None = None,
    ) -> torch.Tensor:
        return torch.where(valid, 0.5, math.nan)


def scanned(pipeline: PerceptionPipeline, terrain: Terrain, scans: int = 10) -> PerceptionPipeline:
    lidar = Mid360(pipeline.config.sim, pipeline.config.robot, seed=0)
    for scan in range(scans):
        pipeline.update(lidar.scan(terrain, Pose2D(0.02 * scan, 0.0, 0.0), 0.1 * scan))
    return pipeline


def config_with(correction: bool) -> M4Config:
    config = M4Config()
    return dataclasses.replace(
        config,
        perception=dataclasses.replace(PerceptionConfig(), prior_correction=correction),
        costmap=dataclasses.replace(config.costmap, warmup_updates=0, initial_cost=-1),
    )


def test_the_costmap_takes_the_corrected_t_and_the_layer_keeps_the_models() -> None:
    terrain = Terrain.flat(4.0, 4.0, 0.02, origin_x_m=-2.0, origin_y_m=-2.0)
    expected = {True: int(traversability_to_cost(np.array([0.8]))[0]), False: 33}
    assert expected[True] == 4
    for correction in (True, False):
        pipeline = scanned(
            PerceptionPipeline(config_with(correction), device="cpu", model=EvenVerdict()), terrain
        )
        layers = pipeline.layers()
        assert layers is not None
        known = layers.traversability[np.isfinite(layers.traversability)]
        assert known.size and (known == 0.5).all(), "the elevation map keeps the model's own T"
        costs = pipeline.costmap().data
        assert set(np.unique(costs[costs >= 0]).tolist()) == {expected[correction]}


def test_with_the_shipped_cnn_the_correction_only_lowers_costs_and_narrows_a_boxs_band() -> None:
    """The real network and the simulated MID-360 before a 0.3 m box: every cell costs no more
    with the correction, T = 0 and free floor are unchanged, and fewer cells are lethal to the
    missions' planner (cost 81 and above)."""
    terrain = Terrain.flat(4.0, 4.0, 0.02, origin_x_m=-2.0, origin_y_m=-2.0).apply(
        [Box(x=1.1, y=0.0, length_m=0.4, width_m=0.4, height_m=0.3)]
    )
    grids = {
        c: scanned(PerceptionPipeline(config_with(c), device="cpu"), terrain).costmap() for c in (True, False)
    }
    on, off = grids[True].data.astype(int), grids[False].data.astype(int)
    known = (on >= 0) & (off >= 0)
    assert np.array_equal(on >= 0, off >= 0)
    assert (on[known] <= off[known]).all() and (on[known] < off[known]).any()
    assert np.array_equal(on[known & (off == 0)], off[known & (off == 0)])
    assert ((on >= 81).sum()) < ((off >= 81).sum())
    assert (on >= 81).any(), "the box itself stays lethal"
