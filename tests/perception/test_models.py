"""The traversability model factory: ``traversability.model`` picks the model the pipeline runs."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from benchmarks.perception_reference import synthetic_scan
from m4bt import cli
from m4bt.config import M4Config, TraversabilityConfig
from m4bt.hardware.interfaces import PointCloudFrame
from m4bt.perception import models
from m4bt.perception.models import (
    build_traversability_model,
    register_traversability_model,
    traversability_model_names,
)
from m4bt.perception.pipeline import PerceptionPipeline
from m4bt.perception.traversability import TraversabilityEstimator
from m4bt.types import Pose2D

TREE = Path(__file__).resolve().parents[2] / "trees" / "default.yaml"


class SteepnessModel:
    """A second, simple model: T falls from 1 to 0 as the height step to a neighbour grows to 0.1 m."""

    def __init__(self, config: TraversabilityConfig, device: torch.device) -> None:
        self.config = config
        self.device = device
        self.calls = 0

    def infer(
        self,
        elevation: torch.Tensor,
        valid: torch.Tensor,
        changed: torch.Tensor | None = None,
        previous: torch.Tensor | None = None,
        wanted: torch.Tensor | None = None,
    ) -> torch.Tensor:
        self.calls += 1
        height = torch.where(valid, elevation, 0.0)[None, None]
        step = torch.nn.functional.max_pool2d(height, 3, 1, 1) + torch.nn.functional.max_pool2d(
            -height, 3, 1, 1
        )
        return torch.where(valid, (1.0 - step[0, 0] / 0.1).clamp(0.0, 1.0), math.nan)


@pytest.fixture
def registry(monkeypatch: pytest.MonkeyPatch) -> None:
    """Registrations made by a test are forgotten after it."""
    monkeypatch.setattr(models, "_FACTORIES", dict(models._FACTORIES))


def test_the_default_config_builds_the_shipped_cnn() -> None:
    assert TraversabilityConfig().model == "cnn"
    assert "cnn" in traversability_model_names()
    model = build_traversability_model(TraversabilityConfig(), "cpu")
    assert isinstance(model, TraversabilityEstimator)
    assert model.device == torch.device("cpu")
    assert isinstance(PerceptionPipeline(M4Config(), device="cpu").model, TraversabilityEstimator)


def test_an_unknown_model_name_is_refused_with_the_names_there_are() -> None:
    config = dataclasses.replace(TraversabilityConfig(), model="lidar_magic")
    with pytest.raises(ValueError, match=r"traversability.model must be one of \('cnn'.*not 'lidar_magic'"):
        build_traversability_model(config, "cpu")
    with pytest.raises(ValueError, match="lidar_magic"):
        PerceptionPipeline(dataclasses.replace(M4Config(), traversability=config), device="cpu")


def test_a_mission_naming_an_unknown_model_is_bad_input(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    mission = tmp_path / "m.yaml"
    mission.write_text(
        f"tree: {TREE}\nworld: {{preset: highbay}}\ngoals: [[9, 5]]\ntime_limit_s: 3\n"
        "config:\n  traversability: {model: lidar_magic}\n"
    )
    monkeypatch.chdir(tmp_path)
    assert cli.main(["run", str(mission), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "traversability.model must be one of ('cnn'" in err and "Traceback" not in err


@pytest.mark.usefixtures("registry")
def test_a_name_is_registered_once() -> None:
    register_traversability_model("steepness", SteepnessModel)
    with pytest.raises(ValueError, match="'steepness' is registered already"):
        register_traversability_model("steepness", SteepnessModel)
    with pytest.raises(ValueError, match="'cnn' is registered already"):
        register_traversability_model("cnn", SteepnessModel)


@pytest.mark.usefixtures("registry")
def test_config_alone_replaces_the_cnn_in_the_pipeline() -> None:
    register_traversability_model("steepness", SteepnessModel)
    base = M4Config()
    config = dataclasses.replace(
        base, traversability=dataclasses.replace(base.traversability, model="steepness")
    )
    pipeline = PerceptionPipeline(config, device="cpu")
    model = pipeline.model
    assert isinstance(model, SteepnessModel) and model.config is config.traversability
    rng = np.random.default_rng(0)
    pose = Pose2D(0.0, 0.0, 0.0)

    def box(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.where((x >= 0.6) & (x < 1.0) & (y >= -0.2) & (y < 0.2), 0.3, 0.0)

    for index in range(25):
        pipeline.update(PointCloudFrame(synthetic_scan(rng, pose, box), (0.1, 0.0, 0.3), pose, 0.1 * index))
    assert model.calls == 25
    grid = pipeline.costmap()
    assert grid.data[grid.world_to_cell(0.6, 0.0)] == 100  # the box's edge: a 0.3 m step
    assert grid.data[grid.world_to_cell(-0.8, 0.5)] == 0  # open floor
