"""The traversability CNN: dense equals per-patch, unknown policy, bad input, weights, thesis results."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from m4bt.config import M4Config, override_problems
from m4bt.perception.elevation_map import ElevationMap
from m4bt.perception.traversability import (
    PatchGeometry,
    TraversabilityEstimator,
    TraversabilityNet,
    WeightsError,
    multiply_adds_per_patch,
    save_weights,
    shipped_weights_path,
)
from m4bt.sim.lidar import Mid360
from m4bt.sim.terrain import Box, Cloth, FloorNoise, Terrain
from m4bt.types import Pose2D

CONFIG = M4Config()


@pytest.fixture(scope="module")
def estimator() -> TraversabilityEstimator:
    return TraversabilityEstimator(CONFIG.traversability, device="cpu")


def scanned_map(features: list, scans: int = 12, seed: int = 0) -> ElevationMap:
    """A fused map of a terrain, scanned by the simulated MID-360 while driving 1.5 m along +x."""
    terrain = Terrain.flat(7.0, 7.0, 0.02).apply(features)
    elevation_map = ElevationMap(CONFIG.elevation_map, "cpu")
    lidar = Mid360(CONFIG.sim, CONFIG.robot, seed=seed)
    for k in range(scans):
        pose = Pose2D(-0.75 + 1.5 * k / (scans - 1), 0.0, 0.0)
        frame = lidar.scan(terrain, pose, stamp_s=0.4 * k)
        elevation_map.update(frame.points, frame.sensor_origin, frame.pose, frame.stamp_s)
    return elevation_map


@pytest.fixture(scope="module")
def obstacle_map() -> ElevationMap:
    return scanned_map(
        [FloorNoise(0.002, 0.3, 1), Box(1.4, 0.6, 0.5, 0.4, 0.2), Cloth(0.3, -1.2, 1.2, 1.0, seed=2)]
    )


def test_network_is_the_thesis_network_with_valid_convolutions_and_pooling() -> None:
    geometry = PatchGeometry.of(CONFIG.traversability)
    assert (geometry.patch, geometry.read, geometry.centre, geometry.features) == (48, 46, 23, 4)
    net = TraversabilityNet(CONFIG.traversability)
    assert [net.conv1.out_channels, net.conv2.out_channels, net.conv3.out_channels] == [32, 64, 64]
    assert [net.fc1.in_features, net.fc1.out_features, net.fc2.out_features, net.out.out_features] == [
        1024,
        128,
        64,
        1,
    ]
    assert 11e6 < multiply_adds_per_patch(CONFIG.traversability) < 12e6
    assert net(torch.zeros(3, 2, 48, 48)).shape == (3,)


def test_dense_inference_equals_patch_by_patch(
    estimator: TraversabilityEstimator, obstacle_map: ElevationMap
) -> None:
    elevation, valid = obstacle_map.elevation, obstacle_map.valid
    dense = estimator.infer(elevation, valid)
    rng = np.random.default_rng(0)
    cells = torch.from_numpy(rng.integers(0, obstacle_map.cells, (1500, 2)))
    patches = estimator.infer_patches(elevation, valid, cells)
    rows, cols = cells[:, 0], cells[:, 1]
    assert torch.equal(torch.isnan(dense[rows, cols]), torch.isnan(patches[rows, cols]))
    judged = ~torch.isnan(patches[rows, cols])
    assert int(judged.sum()) > 800
    assert float((dense[rows, cols] - patches[rows, cols])[judged].abs().max()) <= 1e-5
    known = dense[~torch.isnan(dense)]
    assert float(known.min()) >= 0.0 and float(known.max()) <= 1.0
    assert float(known.min()) < 0.2 and float(known.max()) > 0.8  # both kinds of ground are present
    # Without a subset, the reference evaluates every usable cell of a small map.
    small_elevation, small_valid = elevation[40:80, 50:90], valid[40:80, 50:90]
    small_dense = estimator.infer(small_elevation, small_valid)
    small_patches = estimator.infer_patches(small_elevation, small_valid)
    assert torch.equal(torch.isnan(small_dense), torch.isnan(small_patches))
    assert float(torch.nan_to_num(small_dense - small_patches).abs().max()) <= 1e-5


def test_a_partly_seen_map_gives_the_same_values_as_patch_by_patch(
    estimator: TraversabilityEstimator, obstacle_map: ElevationMap
) -> None:
    """Only the bounding box of the usable cells goes through the network: off the map's corner."""
    elevation, valid = obstacle_map.elevation.clone(), obstacle_map.valid.clone()
    seen = torch.zeros_like(valid)
    seen[55:115, 20:80] = True
    valid &= seen
    elevation[~valid] = math.nan
    dense = estimator.infer(elevation, valid)
    patches = estimator.infer_patches(elevation, valid)
    assert torch.equal(torch.isnan(dense), torch.isnan(patches))
    judged = ~torch.isnan(dense)
    assert int(judged.sum()) > 1000
    assert not bool(judged[:55].any()) and not bool(judged[:, 80:].any())
    assert float((dense - patches)[judged].abs().max()) <= 1e-5


def incremental_against_full(
    estimator: TraversabilityEstimator, elevation_map: ElevationMap
) -> tuple[float, int]:
    """One incremental refresh as the pipeline runs it, checked against a full inference of the
    same map: (largest difference, cells the network evaluated)."""
    changed = elevation_map.take_changed()
    incremental = estimator.infer(
        elevation_map.elevation, elevation_map.valid, changed=changed, previous=elevation_map.traversability
    )
    evaluated = estimator.last_evaluated_cells
    full = estimator.infer(elevation_map.elevation, elevation_map.valid)
    assert torch.equal(torch.isnan(incremental), torch.isnan(full))
    elevation_map.set_traversability(incremental)
    judged = ~torch.isnan(full)
    error = float((incremental - full)[judged].abs().max()) if bool(judged.any()) else 0.0
    return error, evaluated


def test_incremental_inference_equals_full_inference_while_driving(
    estimator: TraversabilityEstimator,
) -> None:
    """Scans of a whole view, scans of a small patch, recentring along both axes: each refresh
    that reuses the earlier values where nothing reached them equals a full inference."""
    terrain = Terrain.flat(9.0, 9.0, 0.02).apply(
        [FloorNoise(0.002, 0.3, 1), Box(1.0, 0.5, 0.5, 0.4, 0.2), Box(-0.8, -0.9, 0.3, 0.6, 0.1)]
    )
    elevation_map = ElevationMap(CONFIG.elevation_map, "cpu")
    lidar = Mid360(CONFIG.sim, CONFIG.robot, seed=3)
    full_cells = elevation_map.cells**2
    evaluated_small: list[int] = []
    for k in range(10):
        step = min(k, 6)  # drives, then stands still
        pose = Pose2D(0.12 * step, -0.07 * step, 0.1 * step)
        frame = lidar.scan(terrain, pose, stamp_s=0.2 * k)
        points = frame.points
        if k >= 4:
            # Only the points of a 0.4 m square ahead: a small part of the map changes.
            body_x, body_y = points[:, 0], points[:, 1]
            points = points[(np.abs(body_x - 1.2) < 0.2) & (np.abs(body_y) < 0.2)]
        stats = elevation_map.update(points, frame.sensor_origin, frame.pose, frame.stamp_s)
        error, evaluated = incremental_against_full(estimator, elevation_map)
        assert error <= 1e-5, f"scan {k}: incremental differs from full by {error}"
        if k >= 4 and stats.recentred == 0:
            evaluated_small.append(evaluated)
    assert elevation_map.totals.recentred >= 3
    # A small change costs a small part of the map (here at most two thirds of it).
    assert evaluated_small and max(evaluated_small) < 0.7 * full_cells
    # No change at all: nothing is evaluated, the earlier values stay.
    error, evaluated = incremental_against_full(estimator, elevation_map)
    assert evaluated == 0 and error <= 1e-5


def test_incremental_inference_needs_both_its_arguments(estimator: TraversabilityEstimator) -> None:
    elevation = torch.zeros(20, 20)
    valid = torch.ones(20, 20, dtype=torch.bool)
    with pytest.raises(ValueError, match="both or neither"):
        estimator.infer(elevation, valid, changed=torch.zeros(20, 20, dtype=torch.bool))
    with pytest.raises(ValueError, match="shape"):
        estimator.infer(
            elevation, valid, changed=torch.zeros(5, 5, dtype=torch.bool), previous=torch.zeros(20, 20)
        )


def test_onnx_runtime_and_torch_give_the_same_map(obstacle_map: ElevationMap) -> None:
    elevation, valid = obstacle_map.elevation, obstacle_map.valid
    by_runtime = {
        runtime: TraversabilityEstimator(CONFIG.traversability, device="cpu", runtime=runtime)
        for runtime in ("torch", "onnxruntime")
    }
    results = {runtime: estimator.infer(elevation, valid) for runtime, estimator in by_runtime.items()}
    assert by_runtime["onnxruntime"].runtime == "onnxruntime"
    judged = ~torch.isnan(results["torch"])
    assert torch.equal(judged, ~torch.isnan(results["onnxruntime"])) and int(judged.sum()) > 5000
    assert float((results["torch"] - results["onnxruntime"])[judged].abs().max()) <= 1e-5
    with pytest.raises(ValueError, match="runtime"):
        TraversabilityEstimator(CONFIG.traversability, device="cpu", runtime="tensorrt")


def test_onnx_runtime_in_bands_gives_the_map_of_one_band(obstacle_map: ElevationMap) -> None:
    elevation, valid = obstacle_map.elevation, obstacle_map.valid
    results = {}
    for bands in (1, 2, 3):
        config = dataclasses.replace(CONFIG.traversability, onnx_bands=bands)
        estimator = TraversabilityEstimator(config, device="cpu", runtime="onnxruntime")
        results[bands] = estimator.infer(elevation, valid)
        assert estimator.last_bands == bands
        # Fewer rows to compute than two bands' (16 each): one band.
        wanted = torch.zeros(valid.shape, dtype=torch.bool)
        wanted[valid.shape[0] // 2 : valid.shape[0] // 2 + 20] = True
        estimator.infer(elevation, valid, wanted=wanted)
        assert estimator.last_bands == 1 and estimator.last_evaluated_cells > 0
    judged = ~torch.isnan(results[1])
    assert int(judged.sum()) > 5000
    for bands in (2, 3):
        assert torch.equal(judged, ~torch.isnan(results[bands]))
        assert float((results[bands] - results[1])[judged].abs().max()) <= 1e-6


def test_the_bfloat16_variant_stays_near_the_exact_map_and_ranks_held_out_cells_alike(
    obstacle_map: ElevationMap,
) -> None:
    """The reduced-precision variant runs in torch whatever 'auto' would pick, gives T within
    0.06 of the exact network on the obstacle map, and its held-out ROC-AUC (six of the
    training's held-out terrains, against the capability labels) is within the 0.005 allowed."""
    from m4bt.learning.training import evaluate, simulate_map, terrain_seeds
    from m4bt.sim.terrain import HELD_OUT_RECIPE

    reduced_config = dataclasses.replace(CONFIG.traversability, precision="bfloat16")
    reduced = TraversabilityEstimator(reduced_config, device="cpu")
    exact = TraversabilityEstimator(CONFIG.traversability, device="cpu")
    assert reduced.runtime == "torch"
    elevation, valid = obstacle_map.elevation, obstacle_map.valid
    fast, slow = reduced.infer(elevation, valid), exact.infer(elevation, valid)
    judged = ~torch.isnan(slow)
    assert torch.equal(judged, ~torch.isnan(fast)) and int(judged.sum()) > 5000
    assert 0.0 < float((fast - slow)[judged].abs().max()) <= 0.06  # reduced, not exact
    seeds = terrain_seeds(CONFIG.traversability.training, held_out=True, count=6)
    held_out = [simulate_map(seed, HELD_OUT_RECIPE, CONFIG) for seed in seeds]
    delta = evaluate(reduced, held_out)["cnn_roc_auc"] - evaluate(exact, held_out)["cnn_roc_auc"]
    assert abs(delta) <= 0.005


def test_the_bfloat16_variant_is_refused_on_onnx_runtime() -> None:
    reduced = dataclasses.replace(CONFIG.traversability, precision="bfloat16")
    with pytest.raises(ValueError, match="bfloat16' runs in torch"):
        TraversabilityEstimator(reduced, device="cpu", runtime="onnxruntime")
    problems = override_problems({"traversability": {"precision": "bfloat16", "runtime": "onnxruntime"}})[1]
    assert [p.paths for p in problems] == [("traversability.precision", "traversability.runtime")]


def test_auto_runtime_is_onnx_runtime_with_one_thread_and_torch_with_more(obstacle_map: ElevationMap) -> None:
    before = torch.get_num_threads()
    chosen = {}
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            estimator = TraversabilityEstimator(CONFIG.traversability, device="cpu")
            estimator.infer(obstacle_map.elevation, obstacle_map.valid)
            chosen[threads] = estimator.runtime
    finally:
        torch.set_num_threads(before)
    assert chosen == {1: "onnxruntime", 2: "torch"}


def test_heights_count_only_relative_to_the_centre(
    estimator: TraversabilityEstimator, obstacle_map: ElevationMap
) -> None:
    elevation, valid = obstacle_map.elevation, obstacle_map.valid
    base = estimator.infer(elevation, valid)
    lifted = estimator.infer(elevation + 0.75, valid)
    judged = ~torch.isnan(base)
    assert torch.equal(judged, ~torch.isnan(lifted))
    assert float((base - lifted)[judged].abs().max()) <= 1e-5


def test_unknown_cells_and_mostly_unknown_patches_give_nan(estimator: TraversabilityEstimator) -> None:
    n = 80
    elevation = torch.zeros(n, n)
    valid = torch.ones(n, n, dtype=torch.bool)
    valid[40, 40] = False  # one unknown cell
    valid[:, :30] = False  # a band the robot never saw
    elevation[~valid] = math.nan
    result = estimator.infer(elevation, valid)
    assert torch.isnan(result[40, 40])  # unknown itself: no guess
    assert bool(torch.isnan(result[:, :30]).all())
    # Cell (40, 30) has the patch columns 7 .. 54, of which 30 .. 54 are known: 52 % >= 50 %.
    assert not bool(torch.isnan(result[40, 30]))
    strict = TraversabilityEstimator(
        dataclasses.replace(CONFIG.traversability, min_known_fraction=0.6), "cpu"
    )
    assert bool(torch.isnan(strict.infer(elevation, valid)[40, 30]))
    assert not bool(torch.isnan(strict.infer(elevation, valid)[40, 60]))
    nothing = estimator.infer(torch.full((20, 20), math.nan), torch.zeros(20, 20, dtype=torch.bool))
    assert bool(torch.isnan(nothing).all())


def test_bad_input_is_refused_or_treated_as_unknown(estimator: TraversabilityEstimator) -> None:
    with pytest.raises(ValueError, match="equal"):
        estimator.infer(torch.zeros(10, 10), torch.ones(10, 11, dtype=torch.bool))
    with pytest.raises(ValueError, match="equal"):
        estimator.infer(torch.zeros(10), torch.ones(10, dtype=torch.bool))
    with pytest.raises(ValueError, match="bool"):
        estimator.infer(torch.zeros(10, 10), torch.ones(10, 10))
    with pytest.raises(ValueError, match="float"):
        estimator.infer(torch.zeros(10, 10, dtype=torch.int32), torch.ones(10, 10, dtype=torch.bool))
    with pytest.raises(ValueError, match="inside"):
        estimator.infer_patches(
            torch.zeros(10, 10), torch.ones(10, 10, dtype=torch.bool), torch.tensor([[10, 0]])
        )
    assert estimator.infer(torch.zeros(0, 0), torch.zeros(0, 0, dtype=torch.bool)).shape == (0, 0)
    elevation = torch.zeros(60, 60)
    elevation[30, 30], elevation[20, 20] = math.nan, math.inf  # marked known, but not finite
    before = estimator.nonfinite_known_total
    result = estimator.infer(elevation, torch.ones(60, 60, dtype=torch.bool))
    assert estimator.nonfinite_known_total == before + 2
    assert torch.isnan(result[30, 30]) and torch.isnan(result[20, 20]) and not torch.isnan(result[30, 31])


def test_weights_load_safely_and_wrong_files_are_refused(tmp_path: Path) -> None:
    with pytest.raises(WeightsError, match="not found"):
        TraversabilityEstimator(CONFIG.traversability, "cpu", weights=tmp_path / "none.pt")
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a torch file")
    with pytest.raises(WeightsError, match="cannot read"):
        TraversabilityEstimator(CONFIG.traversability, "cpu", weights=garbage)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weight": torch.zeros(3)}, foreign)
    with pytest.raises(WeightsError, match="not an m4bt traversability weights file"):
        TraversabilityEstimator(CONFIG.traversability, "cpu", weights=foreign)
    wider = dataclasses.replace(CONFIG.traversability, fc_units=(256, 64))
    with pytest.raises(WeightsError, match="trained for"):
        TraversabilityEstimator(wider, "cpu")  # the shipped weights are for (128, 64)
    saved = tmp_path / "fresh.pt"
    save_weights(TraversabilityNet(wider), wider, saved, {"note": "untrained"})
    loaded = TraversabilityEstimator(wider, "cpu", weights=saved)
    assert loaded.weights_info == {"note": "untrained"} and loaded.device == torch.device("cpu")
    by_config = TraversabilityEstimator(dataclasses.replace(wider, weights_path=str(saved)), "cpu")
    assert by_config.weights_path == saved


def test_shipped_weights_are_small_and_met_the_held_out_target() -> None:
    path = shipped_weights_path()
    assert path.is_file() and path.stat().st_size < 500_000
    payload = torch.load(path, weights_only=True)
    metrics = payload["info"]["held_out_metrics"]
    assert metrics["cnn_roc_auc"] >= 0.95
    assert metrics["cnn_roc_auc"] > metrics["baseline_roc_auc"]


def test_cloth_scores_low_and_open_floor_high(estimator: TraversabilityEstimator) -> None:
    """The thesis's results: open floor T > 0.85, a black cloth on the floor T < 0.4."""
    cloth = Cloth(1.2, 0.0, 1.0, 1.0, wrinkle_amplitude_m=0.02, wrinkle_wavelength_m=0.15, seed=5)
    elevation_map = scanned_map([FloorNoise(0.002, 0.3, 3), cloth], seed=4)
    traversability = estimator.infer(elevation_map.elevation, elevation_map.valid).numpy()
    origin_x, origin_y = elevation_map.grid_origin
    centres = (np.arange(elevation_map.cells) + 0.5) * elevation_map.resolution_m
    x, y = np.meshgrid(origin_x + centres, origin_y + centres)
    on_cloth = (np.abs(x - 1.2) < 0.3) & (np.abs(y) < 0.3)
    open_floor = (np.hypot(x - 0.75, y) < 1.0) & ~((np.abs(x - 1.2) < 0.5 + 0.5) & (np.abs(y) < 0.5 + 0.5))
    assert np.isfinite(traversability[on_cloth]).mean() > 0.9
    assert np.nanmedian(traversability[on_cloth]) < 0.4
    assert np.nanmedian(traversability[open_floor]) > 0.85


def test_wanted_cells_without_a_previous_value_are_computed(
    estimator: TraversabilityEstimator, obstacle_map: ElevationMap
) -> None:
    """With ``wanted`` (the costmap's crop), a cell that had no value before (it was outside an
    earlier crop) is computed even though nothing it reads changed."""
    elevation, valid = obstacle_map.elevation, obstacle_map.valid
    full = estimator.infer(elevation, valid)
    wanted = torch.zeros_like(valid)
    wanted[30:90, 30:90] = True
    previous = full.clone()
    previous[50:70, 50:70] = math.nan
    unchanged = torch.zeros_like(valid)
    result = estimator.infer(elevation, valid, changed=unchanged, previous=previous, wanted=wanted)
    assert torch.equal(torch.isnan(result[wanted]), torch.isnan(full[wanted]))
    judged = wanted & ~torch.isnan(full)
    assert float((result - full)[judged].abs().max()) <= 1e-5
    assert estimator.last_evaluated_cells <= 20 * 20, "only the cells without a value went through"
