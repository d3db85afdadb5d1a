"""The perception pipeline: scans in, elevation map -> traversability -> world costmap out.

The traversability model here is a test-only stand-in (a local height-range rule), so that
these tests check the plumbing, not the CNN; the CNN has its own tests.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any

import numpy as np
import pytest
import torch

from benchmarks.perception_reference import synthetic_scan
from m4bt.clock import ManualClock
from m4bt.config import M4Config, PerceptionConfig
from m4bt.hardware.interfaces import PointCloudFrame
from m4bt.perception.pipeline import PerceptionPipeline
from m4bt.perception.traversability import TraversabilityEstimator
from m4bt.sim.lidar import Mid360
from m4bt.sim.terrain import Box, Terrain
from m4bt.types import CostGrid, Pose2D

SENSOR = (0.1, 0.0, 0.3)


class HeightRangeStandIn:
    """Test-only traversability: 1 at ground level, 0 where any cell of the 3 x 3 block is 0.1 m off it."""

    def __init__(self) -> None:
        self.calls = 0
        self.device = torch.device("cpu")

    def infer(
        self,
        elevation: torch.Tensor,
        valid: torch.Tensor,
        changed: torch.Tensor | None = None,
        previous: torch.Tensor | None = None,
        wanted: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Ignores ``changed``, ``previous`` and ``wanted``: recomputes the whole map."""
        self.calls += 1
        height = torch.where(valid, elevation.abs(), 0.0)[None, None]
        highest = torch.nn.functional.max_pool2d(height, 3, 1, 1)[0, 0]
        return torch.where(valid, (1.0 - highest / 0.1).clamp(0.0, 1.0), math.nan)


def box_terrain(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Floor with a 0.3 m box over x in [0.6, 1.0), y in [-0.2, 0.2)."""
    return np.where((x >= 0.6) & (x < 1.0) & (y >= -0.2) & (y < 0.2), 0.3, 0.0)


def make_pipeline(**perception: Any) -> tuple[PerceptionPipeline, HeightRangeStandIn]:
    config = dataclasses.replace(M4Config(), perception=dataclasses.replace(PerceptionConfig(), **perception))
    model = HeightRangeStandIn()
    return PerceptionPipeline(config, device="cpu", model=model), model


def frames(count: int, seed: int = 0, start_s: float = 0.0) -> list[PointCloudFrame]:
    rng = np.random.default_rng(seed)
    pose = Pose2D(0.0, 0.0, 0.0)
    return [
        PointCloudFrame(synthetic_scan(rng, pose, box_terrain), SENSOR, pose, start_s + 0.1 * i)
        for i in range(count)
    ]


def test_scans_become_a_costmap_with_the_box_costly_and_the_floor_free() -> None:
    pipeline, model = make_pipeline()
    for frame in frames(25):
        pipeline.update(frame)
    assert model.calls == 25 and pipeline.world_costmap.updates_seen == 25
    grid = pipeline.costmap()
    assert isinstance(grid, CostGrid) and grid.shape == (1000, 1000)
    assert grid.data[grid.world_to_cell(0.8, 0.0)] == 100  # on the box
    assert grid.data[grid.world_to_cell(-0.8, 0.5)] == 0  # open floor
    assert grid.data[grid.world_to_cell(2.0, 0.0)] == 50  # outside the trusted crop: still unknown ground
    layers = pipeline.layers()
    assert layers is not None and layers.stamp_s == pytest.approx(2.4)
    row, col = pipeline.elevation_map.world_to_cell(0.8, 0.0)
    assert layers.elevation_m[row, col] == pytest.approx(0.3, abs=0.03)
    assert layers.traversability[row, col] == 0.0
    assert set(pipeline.last_timings) == {"fusion_ms", "traversability_ms", "costmap_ms", "total_ms"}
    assert pipeline.last_timings["total_ms"] >= pipeline.last_timings["fusion_ms"] > 0.0


def test_warm_up_scans_leave_the_costmap_untouched() -> None:
    pipeline, _ = make_pipeline()
    for frame in frames(20):
        pipeline.update(frame)
    assert pipeline.last_costmap_stats is not None and pipeline.last_costmap_stats.warmup
    assert (pipeline.costmap().data == 50).all()


def test_rejected_scans_are_counted_and_change_nothing() -> None:
    pipeline, model = make_pipeline()
    good = frames(22)
    for frame in good:
        pipeline.update(frame)
    before = pipeline.costmap()
    layers_before = pipeline.layers()
    backwards = dataclasses.replace(good[5], pose=Pose2D(3.0, 0.0, 0.0))
    nan_pose = dataclasses.replace(good[-1], pose=Pose2D(math.nan, 0.0, 0.0), stamp_s=9.0)
    pipeline.update(backwards)
    pipeline.update(nan_pose)
    assert pipeline.totals.rejected_stamp == 1 and pipeline.totals.rejected_pose == 1
    assert model.calls == 22
    assert pipeline.costmap() is before and pipeline.layers() is layers_before
    assert pipeline.last_timings["traversability_ms"] == 0.0


def test_traversability_period_thins_refreshes_but_every_scan_is_fused() -> None:
    pipeline, model = make_pipeline(traversability_period_s=0.5)
    for frame in frames(20):
        pipeline.update(frame)
    assert model.calls == 4  # stamps 0.0, 0.5, 1.0, 1.5
    assert pipeline.totals.scans == 20 and pipeline.totals.fused > 0
    assert pipeline.world_costmap.updates_seen == 4


def test_timings_come_from_the_injected_timer() -> None:
    clock = ManualClock()
    config = M4Config()
    pipeline = PerceptionPipeline(config, device="cpu", model=HeightRangeStandIn(), timer=clock)
    pipeline.update(frames(1)[0])
    assert pipeline.last_timings == {
        "fusion_ms": 0.0,
        "traversability_ms": 0.0,
        "costmap_ms": 0.0,
        "total_ms": 0.0,
    }


def test_a_model_with_the_wrong_output_shape_is_a_clear_error() -> None:
    class WrongShape:
        def infer(self, elevation: torch.Tensor, valid: torch.Tensor, **_: object) -> torch.Tensor:
            return torch.zeros(3, 3)

    pipeline = PerceptionPipeline(M4Config(), device="cpu", model=WrongShape())
    with pytest.raises(ValueError, match="shape"):
        pipeline.update(frames(1)[0])


def test_an_empty_cloud_keeps_the_loop_going() -> None:
    pipeline, model = make_pipeline()
    pose = Pose2D(0.0, 0.0, 0.0)
    pipeline.update(PointCloudFrame(np.empty((0, 3), np.float32), SENSOR, pose, 0.0))
    assert model.calls == 1 and pipeline.layers() is not None
    assert pipeline.last_scan_stats is not None and pipeline.last_scan_stats.fused == 0


def test_torch_threads_setting_applies_to_the_process() -> None:
    before = torch.get_num_threads()
    try:
        make_pipeline(torch_threads=1)
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
    try:
        make_pipeline()  # 0: half the CPUs this process may use, at least 1
        assert torch.get_num_threads() == max(1, len(os.sched_getaffinity(0)) // 2)
    finally:
        torch.set_num_threads(before)


def test_the_simulated_mid360_and_the_map_agree_on_frames() -> None:
    """The simulator's body-frame scans of a box put the box where it is in the world."""
    config = M4Config()
    terrain = Terrain.flat(12.0, 12.0, 0.02).apply(
        [Box(x=1.2, y=0.3, length_m=0.4, width_m=0.4, height_m=0.2)]
    )
    lidar = Mid360(config.sim, config.robot, seed=0)
    pipeline = PerceptionPipeline(config, device="cpu", model=HeightRangeStandIn())
    for scan in range(24):
        pose = Pose2D(0.02 * scan, 0.0, 0.3)
        pipeline.update(lidar.scan(terrain, pose, 0.1 * scan))
    layers = pipeline.layers()
    assert layers is not None
    row, col = pipeline.elevation_map.world_to_cell(1.2, 0.3)
    assert layers.elevation_m[row, col] == pytest.approx(0.2, abs=0.02)
    row, col = pipeline.elevation_map.world_to_cell(0.0, -0.8)
    assert layers.elevation_m[row, col] == pytest.approx(0.0, abs=0.02)
    grid = pipeline.costmap()
    assert grid.data[grid.world_to_cell(1.2, 0.3)] == 100 and grid.data[grid.world_to_cell(0.0, -0.8)] == 0


def test_default_model_is_the_shipped_cnn() -> None:
    pipeline = PerceptionPipeline(M4Config(), device="cpu")
    assert isinstance(pipeline.model, TraversabilityEstimator)
    for frame in frames(3):
        pipeline.update(frame)
    layers = pipeline.layers()
    assert layers is not None
    known = ~np.isnan(layers.traversability)
    assert known.sum() > 0.2 * known.size
    assert (layers.traversability[known] >= 0.0).all() and (layers.traversability[known] <= 1.0).all()
    assert not known[~layers.valid].any()  # never a value where the elevation is unknown


def test_the_cnn_runs_on_the_costmaps_crop_only_and_the_costmap_is_the_same() -> None:
    """``traversability_area: crop`` (the default) runs the shipped CNN on the cells that the
    costmap reads; the costmap and those cells' T equal a run on the whole map."""
    rng = np.random.default_rng(3)
    driven = [
        PointCloudFrame(
            synthetic_scan(rng, Pose2D(0.05 * i, 0.0, 0.0), box_terrain),
            SENSOR,
            Pose2D(0.05 * i, 0.0, 0.0),
            0.1 * i,
        )
        for i in range(8)
    ]
    pipelines = {}
    for area in ("crop", "map"):
        config = M4Config()
        config = dataclasses.replace(
            config,
            perception=dataclasses.replace(config.perception, traversability_area=area),
            costmap=dataclasses.replace(config.costmap, warmup_updates=0),
        )
        pipeline = PerceptionPipeline(config, device="cpu")
        evaluated = []
        for frame in driven:
            pipeline.update(frame)
            model = pipeline.model
            assert isinstance(model, TraversabilityEstimator)
            evaluated.append(model.last_evaluated_cells)
        pipelines[area] = (pipeline, evaluated)
    crop, crop_evaluated = pipelines["crop"]
    whole, whole_evaluated = pipelines["map"]
    assert M4Config().perception.traversability_area == "crop"
    assert np.array_equal(crop.costmap().data, whole.costmap().data), "the costmap does not change"
    assert sum(crop_evaluated) < 0.6 * sum(whole_evaluated), "about half the cells go through the network"
    cells = crop.elevation_map.cells
    rows, cols = crop.world_costmap.crop_slices(cells, cells, crop.elevation_map.resolution_m)
    crop_layers, whole_layers = crop.layers(), whole.layers()
    assert crop_layers is not None and whole_layers is not None
    inside_crop, inside_whole = (
        crop_layers.traversability[rows, cols],
        whole_layers.traversability[rows, cols],
    )
    assert np.array_equal(np.isnan(inside_crop), np.isnan(inside_whole))
    assert np.nanmax(np.abs(inside_crop - inside_whole)) <= 1e-5
    outside = np.ones((cells, cells), dtype=bool)
    outside[rows, cols] = False
    assert np.isfinite(whole_layers.traversability[outside]).sum() > 1000, "the whole map has values there"
    assert (
        np.isfinite(crop_layers.traversability[outside]).sum()
        < 0.2 * np.isfinite(whole_layers.traversability[outside]).sum()
    ), "outside the crop only cells kept from an earlier crop (their inputs unchanged) have T"
