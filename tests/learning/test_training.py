"""Training data through the robot's fusion path, seeds, the ROC-AUC, and the CLI end to end."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from m4bt.cli import main as m4bt_main
from m4bt.config import M4Config
from m4bt.learning.training import calibration_figures, roc_auc, simulate_map, terrain_seeds
from m4bt.perception.traversability import TraversabilityEstimator
from m4bt.sim.terrain import TerrainRecipe

CONFIG = M4Config()


def test_roc_auc_counts_ranked_pairs() -> None:
    labels = np.array([0, 0, 1, 1], dtype=np.float32)
    assert roc_auc(np.array([0.1, 0.2, 0.8, 0.9]), labels) == 1.0
    assert roc_auc(np.array([0.9, 0.8, 0.2, 0.1]), labels) == 0.0
    assert roc_auc(np.array([0.5, 0.5, 0.5, 0.5]), labels) == 0.5
    assert roc_auc(np.array([0.1, 0.6, 0.5, 0.9]), labels) == 0.75
    assert math.isnan(roc_auc(np.array([0.1, 0.2]), np.array([1.0, 1.0])))


def test_calibration_figures_score_t_as_a_probability() -> None:
    positive = np.array([True] * 8 + [False] * 2)
    even = calibration_figures(np.full(10, 0.5), positive, "x_")
    assert even["x_brier"] == pytest.approx(0.25)
    assert even["x_calibration_error"] == pytest.approx(0.3)  # T 0.5 where 80 % are traversable
    honest = calibration_figures(np.full(10, 0.8), positive, "x_")
    assert honest["x_calibration_error"] == pytest.approx(0.0) and honest["x_brier"] == pytest.approx(0.16)
    sharp = calibration_figures(positive.astype(float), positive, "x_")
    assert sharp["x_brier"] == 0.0 and sharp["x_calibration_error"] == 0.0


def test_training_and_held_out_seeds_never_meet() -> None:
    training = CONFIG.traversability.training
    train = set(terrain_seeds(training, False, 1000))
    held_out = set(terrain_seeds(training, True, 1000))
    assert len(train) == len(held_out) == 1000 and not train & held_out
    other_base = set(terrain_seeds(dataclasses.replace(training, seed=1), False, 1000))
    assert not other_base & (train | held_out)
    with pytest.raises(ValueError, match="at most"):
        terrain_seeds(training, False, 600_000)


def test_simulated_maps_come_through_the_fusion_and_are_deterministic() -> None:
    first = simulate_map(5, TerrainRecipe(), CONFIG)
    again = simulate_map(5, TerrainRecipe(), CONFIG)
    assert torch.equal(first.valid, again.valid)
    assert torch.equal(torch.nan_to_num(first.elevation), torch.nan_to_num(again.elevation))
    assert first.elevation.shape == (125, 125)
    # A fused map: unknown cells (shadows, the sparse rim) and noisy but close heights.
    known = first.valid.float().mean()
    assert 0.3 < float(known) < 0.98
    assert bool(torch.isnan(first.elevation[~first.valid]).all())
    labels = first.labels
    assert set(np.unique(labels[~torch.isnan(labels)].numpy())) <= {0.0, 1.0}
    assert 0.3 < float(torch.nanmean(labels)) < 0.99
    assert first.trusted.sum() == 75 * 75  # the central 3 m x 3 m that updates the costmap


def test_the_train_command_writes_loadable_weights_with_its_metrics(tmp_path: Path, capsys) -> None:
    output, metrics_file = tmp_path / "cnn.pt", tmp_path / "metrics.json"
    status = m4bt_main(
        [
            "train",
            "traversability",
            "--output",
            str(output),
            "--train-terrains",
            "2",
            "--held-out-terrains",
            "1",
            "--steps",
            "2",
            "--metrics-json",
            str(metrics_file),
        ]
    )
    assert status == 0
    printed = capsys.readouterr().out
    assert "cnn_roc_auc" in printed and "baseline_roc_auc" in printed
    metrics = json.loads(metrics_file.read_text())
    assert metrics["cells"] > 1000 and 0.0 <= metrics["baseline_roc_auc"] <= 1.0
    estimator = TraversabilityEstimator(CONFIG.traversability, "cpu", weights=output)
    assert estimator.weights_info["held_out_metrics"]["cells"] == metrics["cells"]
    assert estimator.weights_info["training"]["steps"] == 2
    assert estimator.traversable_prior == metrics["train_cells_positive_fraction"]
    for name in ("cnn_brier", "cnn_corrected_brier", "cnn_corrected_calibration_error"):
        assert 0.0 <= metrics[name] <= 1.0
    with pytest.raises(SystemExit):
        m4bt_main(["train", "traversability", "--steps", "0"])
    with pytest.raises(SystemExit) as help_exit:
        m4bt_main(["train", "--help"])
    assert help_exit.value.code == 0
