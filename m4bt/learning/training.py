"""``m4bt train traversability``: train the CNN on simulated maps labelled by the capability model.

Data. Each terrain comes from :func:`m4bt.sim.terrain.random_terrain` with its own seed. The
simulated MID-360 (:mod:`m4bt.sim.lidar`) scans it from a robot driving a straight line
through the centre, and every scan goes through :class:`~m4bt.perception.elevation_map.ElevationMap`,
the robot's own fusion, so the network learns on maps like the robot's: noisy, with holes
and shadows. Labels are the capability model (:mod:`m4bt.learning.capability`) on the true
terrain at each map cell's centre.

Training. The dense (a trous) form of the network runs on whole maps, so that one pass
trains on every labelled cell of a map at once; this equals per-patch training (dropout
is drawn per cell). The maps are rotated and mirrored at random (traversability has no
heading). The loss is binary cross-entropy with the classes weighted equally.

Held-out. Terrains with seeds never used in training, drawn from
:data:`~m4bt.sim.terrain.HELD_OUT_RECIPE`, whose parameter ranges differ from the training
recipe. The run prints ROC-AUC against the capability labels for the CNN and for the
plain geometric baseline (:func:`~m4bt.learning.capability.geometric_baseline`) on the
same cells, and stores them with the weights.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F  # noqa: N812 - the usual torch alias

from m4bt.clock import WallClock
from m4bt.config import M4Config, TraversabilityTrainingConfig
from m4bt.learning.capability import capability_labels, geometric_baseline
from m4bt.perception.device import resolve_device
from m4bt.perception.elevation_map import ElevationMap
from m4bt.perception.steps import CapabilityLimits
from m4bt.perception.traversability import (
    PatchGeometry,
    TraversabilityEstimator,
    TraversabilityNet,
    corrected_for_prior,
    prepare_map,
    save_weights,
    shipped_weights_path,
)
from m4bt.sim.lidar import Mid360
from m4bt.sim.terrain import HELD_OUT_RECIPE, Material, TerrainRecipe, random_terrain
from m4bt.types import Pose2D

HELD_OUT_SEED_OFFSET = 500_000
SEEDS_PER_BASE = 1_000_000


@dataclass
class SimulatedMap:
    """One fused elevation map with its labels, all (H, W) on the CPU."""

    seed: int
    elevation: torch.Tensor
    """Metres, NaN unknown (the map's elevation layer)."""
    valid: torch.Tensor
    labels: torch.Tensor
    """Capability labels: 1 traversable, 0 not, NaN undefined."""
    cloth: torch.Tensor
    """True where the cell's centre lies on cloth."""
    baseline: npt.NDArray[np.float64]
    """Geometric baseline score (above 1: untraversable), NaN where it has none."""
    trusted: torch.Tensor
    """True in the central part that updates the costmap (crop minus edge buffer)."""


def terrain_seeds(config: TraversabilityTrainingConfig, held_out: bool, count: int) -> list[int]:
    """The terrain seeds of the training or held-out set; the two sets never overlap."""
    base = config.seed * SEEDS_PER_BASE + (HELD_OUT_SEED_OFFSET if held_out else 0)
    if count > HELD_OUT_SEED_OFFSET:
        raise ValueError(f"at most {HELD_OUT_SEED_OFFSET} terrains per set")
    return [base + i for i in range(count)]


def simulate_map(seed: int, recipe: TerrainRecipe, config: M4Config) -> SimulatedMap:
    """Generate a terrain, drive the robot through it while scanning, fuse and label the map."""
    training = config.traversability.training
    rng = np.random.default_rng(seed)
    heading = float(rng.uniform(0.0, 2.0 * math.pi))
    travel_m = float(rng.uniform(*training.robot_travel_m))
    half = travel_m / 2.0
    start = (-half * math.cos(heading), -half * math.sin(heading))
    end = (half * math.cos(heading), half * math.sin(heading))
    terrain = random_terrain(
        seed, recipe, training.terrain_size_m, training.terrain_resolution_m, (start, end)
    )
    elevation_map = ElevationMap(config.elevation_map, "cpu")
    lidar = Mid360(config.sim, config.robot, seed=seed)
    low, high = training.scans_per_map
    scans = int(rng.integers(low, high + 1))
    scan_spacing_s = travel_m / max(scans - 1, 1) / config.energy.drive_speed_mps
    for k in range(scans):
        along = k / max(scans - 1, 1)
        pose = Pose2D(
            start[0] + along * (end[0] - start[0]),
            start[1] + along * (end[1] - start[1]),
            heading + float(rng.normal(0.0, 0.05)),
        )
        frame = lidar.scan(terrain, pose, stamp_s=k * scan_spacing_s)
        elevation_map.update(frame.points, frame.sensor_origin, frame.pose, frame.stamp_s)

    cells, resolution = elevation_map.cells, elevation_map.resolution_m
    origin_x, origin_y = elevation_map.grid_origin
    centres = (np.arange(cells) + 0.5) * resolution
    grid_x, grid_y = np.meshgrid(origin_x + centres, origin_y + centres)
    limits = capability_limits(config)
    labels = capability_labels(terrain, limits).at(grid_x, grid_y)
    elevation = elevation_map.elevation.clone()
    valid = elevation_map.valid.clone()
    baseline = geometric_baseline(elevation.numpy(), valid.numpy(), resolution, limits)
    crop = min(config.costmap.crop_m, config.elevation_map.length_m) - 2.0 * config.costmap.edge_buffer_m
    robot_x, robot_y = elevation_map.center_xy
    trusted = (np.abs(grid_x - robot_x) <= crop / 2.0) & (np.abs(grid_y - robot_y) <= crop / 2.0)
    return SimulatedMap(
        seed=seed,
        elevation=elevation,
        valid=valid,
        labels=torch.from_numpy(labels),
        cloth=torch.from_numpy(terrain.material_at(grid_x, grid_y) == Material.CLOTH),
        baseline=baseline,
        trusted=torch.from_numpy(trusted),
    )


def capability_limits(config: M4Config) -> CapabilityLimits:
    """The capability rules with M4's track width and ground clearance."""
    return CapabilityLimits.of(
        config.traversability.capability, config.robot.track_width_m, config.robot.ground_clearance_m
    )


def simulate_maps(
    seeds: Sequence[int], recipe: TerrainRecipe, config: M4Config, log: Callable[[str], None]
) -> list[SimulatedMap]:
    """:func:`simulate_map` for every seed, logging progress."""
    maps = []
    for index, seed in enumerate(seeds):
        maps.append(simulate_map(seed, recipe, config))
        if (index + 1) % 20 == 0 or index + 1 == len(seeds):
            log(f"  simulated {index + 1}/{len(seeds)} maps")
    return maps


def _augment(tensor: torch.Tensor, rotation: int, mirror: bool) -> torch.Tensor:
    """Rotate (H, W) by ``rotation`` quarter turns and mirror it left-right when asked."""
    turned = torch.rot90(tensor, rotation, dims=(0, 1))
    return torch.flip(turned, dims=(1,)) if mirror else turned


def _crop_sample(
    sample: SimulatedMap, config: M4Config, geometry: PatchGeometry, rng: np.random.Generator
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A random crop of a randomly rotated and mirrored map: its canvas, labels and training mask.

    The crop is centred on a labelled usable cell, an untraversable one half of the time.
    """
    crop = config.traversability.training.crop_cells
    rotation, mirror = int(rng.integers(0, 4)), bool(rng.integers(0, 2))
    labels = _augment(sample.labels, rotation, mirror)
    prepared = prepare_map(
        _augment(sample.elevation, rotation, mirror),
        _augment(sample.valid, rotation, mirror),
        config.traversability,
        geometry,
    )
    trainable = prepared.usable & ~torch.isnan(labels)
    negatives = trainable & (labels < 0.5)
    pool = negatives if bool(negatives.any()) and rng.random() < 0.5 else trainable
    candidates = pool.nonzero()
    rows, cols = labels.shape
    if candidates.shape[0] == 0:
        centre_row, centre_col = rows // 2, cols // 2
    else:
        centre_row, centre_col = (int(v) for v in candidates[int(rng.integers(0, candidates.shape[0]))])
    top = min(max(centre_row - crop // 2, 0), rows - crop)
    left = min(max(centre_col - crop // 2, 0), cols - crop)
    span = geometry.read - 1
    canvas = prepared.canvas[:, top : top + crop + span, left : left + crop + span]
    window = (slice(top, top + crop), slice(left, left + crop))
    return canvas, torch.nan_to_num(labels[window]), trainable[window]


def train_network(
    maps: Sequence[SimulatedMap], config: M4Config, device: torch.device, log: Callable[[str], None]
) -> TraversabilityNet:
    """Train a fresh network on crops of ``maps`` with the dense form on ``device``; deterministic
    in the training seed (on one thread)."""
    training = config.traversability.training
    torch.manual_seed(training.seed)
    rng = np.random.default_rng(training.seed)
    net = TraversabilityNet(config.traversability).to(device)
    if device.type == "cpu":
        net.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    optimiser = torch.optim.AdamW(
        net.parameters(), lr=training.learning_rate, weight_decay=training.weight_decay
    )
    schedule = torch.optim.lr_scheduler.OneCycleLR(
        optimiser, max_lr=training.learning_rate, total_steps=training.steps, pct_start=0.1
    )
    net.train()
    running = 0.0
    report_every = max(training.steps // 10, 1)
    for step in range(training.steps):
        chosen = rng.choice(len(maps), size=training.batch_crops, replace=len(maps) < training.batch_crops)
        crops = [_crop_sample(maps[int(index)], config, net.geometry, rng) for index in chosen]
        batch = torch.stack([canvas for canvas, _, _ in crops]).to(device)
        if device.type == "cpu":
            batch = batch.contiguous(memory_format=torch.channels_last)
        mask = torch.stack([trainable for _, _, trainable in crops]).to(device)
        target = torch.stack([labels for _, labels, _ in crops]).to(device)[mask]
        # Equal weight for both classes within the batch.
        positive = target > 0.5
        positives = float(positive.sum())
        negatives = float(target.numel()) - positives
        weight = torch.where(positive, 0.5 / max(positives, 1.0), 0.5 / max(negatives, 1.0)) * target.numel()
        loss = F.binary_cross_entropy_with_logits(net.dense(batch)[mask], target, weight=weight)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        schedule.step()
        running += float(loss.detach())
        if (step + 1) % report_every == 0:
            log(f"  step {step + 1}/{training.steps}: loss {running / report_every:.4f}")
            running = 0.0
    net.eval()
    return net.cpu()


def roc_auc(scores: npt.NDArray[np.floating], labels: npt.NDArray[np.floating]) -> float:
    """Area under the ROC curve of ``scores`` for the positive class ``labels == 1`` (ties count half).

    NaN when one class is absent.
    """
    from scipy.stats import rankdata

    positive = labels > 0.5
    n_pos, n_neg = int(positive.sum()), int((~positive).sum())
    if n_pos == 0 or n_neg == 0:
        return math.nan
    ranks = rankdata(scores)
    return float((ranks[positive].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


def calibration_figures(
    t: npt.NDArray[np.floating], positive: npt.NDArray[np.bool_], prefix: str
) -> dict[str, float]:
    """How well T reads as the probability of a traversable label: the Brier score (mean squared
    error) and the expected calibration error over ten equal bins of T (the cell-weighted mean gap
    between a bin's mean T and its traversable fraction)."""
    if t.size == 0:
        return {f"{prefix}brier": math.nan, f"{prefix}calibration_error": math.nan}
    bins = np.clip((t * 10.0).astype(np.int64), 0, 9)
    gap = 0.0
    for index in np.unique(bins):
        in_bin = bins == index
        gap += abs(float(t[in_bin].mean()) - float(positive[in_bin].mean())) * float(in_bin.mean())
    return {
        f"{prefix}brier": float(np.mean((t - positive) ** 2)),
        f"{prefix}calibration_error": gap,
    }


def evaluate(
    estimator: TraversabilityEstimator, maps: Sequence[SimulatedMap], prior: float | None = None
) -> dict[str, float]:
    """Held-out figures of the CNN and of the geometric baseline on the cells both can judge; with
    ``prior`` (the training maps' traversable fraction), also the CNN's calibration with its T
    corrected to that prior, as the pipeline corrects it (``perception.prior_correction``)."""
    cnn, baseline, labels, cloth, trusted = [], [], [], [], []
    for sample in maps:
        traversability = estimator.infer(sample.elevation, sample.valid).cpu().numpy()
        label = sample.labels.numpy()
        judged = np.isfinite(traversability) & np.isfinite(label) & np.isfinite(sample.baseline)
        cnn.append(traversability[judged])
        baseline.append(sample.baseline[judged])
        labels.append(label[judged])
        cloth.append(sample.cloth.numpy()[judged])
        trusted.append(sample.trusted.numpy()[judged])
    t, score, y = np.concatenate(cnn), np.concatenate(baseline), np.concatenate(labels)
    on_cloth, central = np.concatenate(cloth), np.concatenate(trusted)
    positive = y > 0.5
    return {
        "cells": int(y.size),
        "positive_fraction": float(positive.mean()) if y.size else math.nan,
        "cnn_roc_auc": roc_auc(t, y),
        "baseline_roc_auc": roc_auc(-score, y),
        "cnn_roc_auc_trusted_crop": roc_auc(t[central], y[central]),
        "baseline_roc_auc_trusted_crop": roc_auc(-score[central], y[central]),
        "cnn_accuracy_at_0_5": float(((t >= 0.5) == positive).mean()) if y.size else math.nan,
        "baseline_accuracy_at_1": float(((score <= 1.0) == positive).mean()) if y.size else math.nan,
        "cloth_cells": int(on_cloth.sum()),
        "cloth_median_t": float(np.median(t[on_cloth])) if on_cloth.any() else math.nan,
        "cloth_fraction_below_0_4": float((t[on_cloth] < 0.4).mean()) if on_cloth.any() else math.nan,
        "cloth_baseline_fraction_flagged": float((score[on_cloth] > 1.0).mean())
        if on_cloth.any()
        else math.nan,
        "traversable_median_t": float(np.median(t[positive])) if positive.any() else math.nan,
        "traversable_fraction_above_0_85": float((t[positive] > 0.85).mean()) if positive.any() else math.nan,
        **calibration_figures(t, positive, "cnn_"),
        **(_corrected_figures(t, positive, on_cloth, prior) if prior is not None else {}),
    }


def _corrected_figures(
    t: npt.NDArray[np.floating],
    positive: npt.NDArray[np.bool_],
    on_cloth: npt.NDArray[np.bool_],
    prior: float,
) -> dict[str, float]:
    """The calibration figures of T corrected to ``prior``, and its cloth figure."""
    corrected = corrected_for_prior(torch.from_numpy(t.astype(np.float64)), prior).numpy()
    return {
        **calibration_figures(corrected, positive, "cnn_corrected_"),
        "cnn_corrected_accuracy_at_0_5": float(((corrected >= 0.5) == positive).mean())
        if t.size
        else math.nan,
        "cloth_corrected_fraction_below_0_4": float((corrected[on_cloth] < 0.4).mean())
        if on_cloth.any()
        else math.nan,
    }


def run_training(config: M4Config, output: Path, log: Callable[[str], None]) -> dict[str, Any]:
    """Simulate, train, save the weights (float16) to ``output`` and return the held-out figures."""
    training = config.traversability.training
    timer = WallClock()
    start_s = timer.now()
    log(f"simulating {training.train_terrains} training maps")
    train_maps = simulate_maps(
        terrain_seeds(training, False, training.train_terrains), TerrainRecipe(), config, log
    )
    log(f"simulating {training.held_out_terrains} held-out maps (held-out recipe, unseen seeds)")
    held_out_maps = simulate_maps(
        terrain_seeds(training, True, training.held_out_terrains), HELD_OUT_RECIPE, config, log
    )
    simulated_s = timer.now()
    device = resolve_device(None)
    log(f"training {training.steps} steps of {training.batch_crops} crops, {len(train_maps)} maps, {device}")
    net = train_network(train_maps, config, device, log)
    trained_s = timer.now()
    info: dict[str, Any] = {
        "training": dataclasses.asdict(training),
        "capability": dataclasses.asdict(config.traversability.capability),
    }
    save_weights(net, config.traversability, output, info)
    # Evaluate what was saved (float16 weights), through the public estimator.
    estimator = TraversabilityEstimator(config.traversability, device="cpu", weights=output)
    positive_fraction = evaluate_positive_fraction(train_maps)
    metrics = evaluate(estimator, held_out_maps, positive_fraction if 0.0 < positive_fraction < 1.0 else None)
    metrics["train_cells_positive_fraction"] = positive_fraction
    metrics["simulation_s"] = simulated_s - start_s
    metrics["training_s"] = trained_s - simulated_s
    metrics["total_s"] = timer.now() - start_s
    info["held_out_metrics"] = metrics
    save_weights(net, config.traversability, output, info)
    return metrics


def evaluate_positive_fraction(maps: Sequence[SimulatedMap]) -> float:
    """Fraction of the labelled cells that are traversable."""
    labels = np.concatenate([m.labels.numpy().ravel() for m in maps])
    labels = labels[np.isfinite(labels)]
    return float((labels > 0.5).mean()) if labels.size else math.nan


QUICK = {"train_terrains": 12, "held_out_terrains": 6, "steps": 30}
"""The ``--quick`` run: a smoke test of the whole path in about a minute, not for shipping."""


def cli_main(argv: list[str]) -> int:
    """``m4bt train traversability [--output PATH] [--seed N] ...``; returns the exit status."""
    defaults = TraversabilityTrainingConfig()
    parser = argparse.ArgumentParser(
        prog="m4bt train",
        description="Train the traversability CNN on simulated terrains (labelled by the capability "
        "model), write its weights and print held-out metrics. The weights go to a new run folder "
        "runs/train-traversability-NNN/ unless --output is given; the shipped weights "
        f"({shipped_weights_path()}) change only if --output names them. A mission uses other weights "
        "with 'config: {traversability: {weights_path: FILE}}'.",
    )
    parser.add_argument("model", choices=["traversability"], help="what to train")
    parser.add_argument(
        "--output",
        type=Path,
        default=None,
        help="weights file to write (default: runs/train-traversability-NNN/traversability.pt)",
    )
    parser.add_argument("--seed", type=int, default=defaults.seed, help="base seed of terrains and training")
    parser.add_argument("--train-terrains", type=int, default=defaults.train_terrains)
    parser.add_argument("--held-out-terrains", type=int, default=defaults.held_out_terrains)
    parser.add_argument("--steps", type=int, default=defaults.steps, help="optimiser steps")
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch CPU threads (0: torch's default); one keeps the time predictable on a shared "
        "machine and the weights bitwise reproducible",
    )
    parser.add_argument("--quick", action="store_true", help=f"a small smoke run: {QUICK}")
    parser.add_argument("--metrics-json", type=Path, help="also write the held-out figures to this file")
    args = parser.parse_args(argv)
    overrides: dict[str, Any] = {
        "seed": args.seed,
        "train_terrains": args.train_terrains,
        "held_out_terrains": args.held_out_terrains,
        "steps": args.steps,
    }
    if args.quick:
        overrides.update(QUICK)
    if min(overrides["train_terrains"], overrides["held_out_terrains"], overrides["steps"]) < 1:
        parser.error("terrain counts and steps must be at least 1")
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    config = M4Config()
    training = dataclasses.replace(config.traversability.training, **overrides)
    config = dataclasses.replace(
        config, traversability=dataclasses.replace(config.traversability, training=training)
    )

    def log(message: str) -> None:
        print(message, file=sys.stderr, flush=True)

    if args.output is None:
        from m4bt.report import new_run_folder

        args.output = new_run_folder(Path("runs"), "train-traversability") / "traversability.pt"
    metrics = run_training(config, args.output, log)
    print(f"weights written to {args.output}")
    print(f"use them in a mission with: config: {{traversability: {{weights_path: {args.output}}}}}")
    print("held-out metrics (capability labels, cells both the CNN and the baseline judge):")
    for key, value in metrics.items():
        print(f"  {key:<36} {value:.4f}" if isinstance(value, float) else f"  {key:<36} {value}")
    if args.metrics_json:
        args.metrics_json.write_text(json.dumps(metrics, indent=2) + "\n")
    return 0
